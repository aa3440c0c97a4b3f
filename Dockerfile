FROM python:3.11-slim
WORKDIR /srv/cellgauge
COPY pyproject.toml README.md alembic.ini ./
COPY app app
COPY measurement measurement
COPY migrations migrations
COPY static static
RUN pip install --no-cache-dir -e .
ENV CELLGAUGE_DATA_DIR=/var/lib/cellgauge CELLGAUGE_HOST=0.0.0.0
EXPOSE 8000
CMD ["cellgauge", "serve"]
