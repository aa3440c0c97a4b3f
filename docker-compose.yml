# The embedded deployment in a container: API, UI and the local worker pool in one service,
# SQLite and image files on a named volume. (Celery workers, Redis and PostgreSQL for a
# scaled-out plant come with the scale-out work.)
services:
  api:
    build: .
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      CELLGAUGE_DATA_DIR: /var/lib/cellgauge
      CELLGAUGE_HOST: 0.0.0.0
    volumes:
      - cellgauge-data:/var/lib/cellgauge
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

volumes:
  cellgauge-data:
