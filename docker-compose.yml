# The scaled-out deployment: the API publishes jobs to Redis, Celery workers run them, and
# both keep job state and results in PostgreSQL and images on one shared volume.
#
#   docker compose up -d --scale worker=3
#
# The embedded deployment needs none of this: `docker run -p 8000:8000 <image>` runs
# `cellgauge serve` with SQLite and a local worker pool.

x-cellgauge: &cellgauge
  build: .
  environment: &env
    CELLGAUGE_DATA_DIR: /var/lib/cellgauge
    CELLGAUGE_DATABASE_URL: postgresql+psycopg://cellgauge:cellgauge@postgres:5432/cellgauge
    CELLGAUGE_BROKER_URL: redis://redis:6379/0
  volumes:
    - cellgauge-data:/var/lib/cellgauge  # blobs: written by the API and workers, read by all
  restart: unless-stopped

services:
  postgres:
    image: postgres:15-alpine
    environment:
      POSTGRES_USER: cellgauge
      POSTGRES_PASSWORD: cellgauge
      POSTGRES_DB: cellgauge
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "cellgauge", "-d", "cellgauge"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  redis:
    # Append-only file: queued messages survive a Redis restart (the API re-offers any
    # that are lost anyway).
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  migrate:
    <<: *cellgauge
    command: ["cellgauge", "db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    <<: *cellgauge
    command: ["cellgauge", "serve"]
    environment:
      <<: *env
      CELLGAUGE_HOST: 0.0.0.0
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 5

  worker:
    <<: *cellgauge
    command: ["cellgauge", "worker"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "cellgauge", "ping"]
      interval: 30s
      timeout: 15s
      start_period: 60s
      retries: 3
    # SIGTERM lets running jobs finish; a job still running when the grace ends is killed
    # and runs again on another worker.
    stop_grace_period: 120s

volumes:
  cellgauge-data:
  postgres-data:
  redis-data:
