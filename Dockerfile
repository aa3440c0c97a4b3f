FROM python:3.11-slim
WORKDIR /srv/cellgauge
COPY pyproject.toml constraints.txt README.md alembic.ini ./
COPY app app
COPY measurement measurement
COPY migrations migrations
COPY static static
RUN pip install --no-cache-dir -c constraints.txt -e ".[scale]"
# Not root: Celery refuses to be comfortable as root, and nothing here needs it. The data
# directory belongs to the user, so a named volume mounted there does too.
RUN useradd --system --uid 1000 --home-dir /var/lib/cellgauge cellgauge \
    && mkdir -p /var/lib/cellgauge && chown cellgauge /var/lib/cellgauge
USER cellgauge
ENV CELLGAUGE_DATA_DIR=/var/lib/cellgauge CELLGAUGE_HOST=0.0.0.0
EXPOSE 8000
CMD ["cellgauge", "serve"]
