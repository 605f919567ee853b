# Distributed mode: Redis (AOF persistence) is both the Celery broker and the durable job store;
# the API; and scalable workers, which need nothing but Redis (run them on any machine):
#   docker compose up --scale worker=4
# and, optionally, a Prometheus scraping the API's /metrics (http://127.0.0.1:9090):
#   docker compose --profile monitoring up
services:
  redis:
    image: redis:7-alpine
    # AOF, fsync every second: the job store survives a restart of Redis
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  api:
    build: .
    command: ["millstab", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      MILLSTAB_BROKER_URL: redis://redis:6379/0
      MILLSTAB_STORE_URL: redis://redis:6379/0
      MILLSTAB_DATA_DIR: /data
    ports:
      - "127.0.0.1:8000:8000"
    # no volume: jobs, API keys and uploaded campaigns are all in the job store (Redis), so API
    # replicas share them
    depends_on:
      redis:
        condition: service_healthy

  worker:
    build: .
    command: ["millstab", "worker", "--concurrency", "1"]
    environment:
      MILLSTAB_BROKER_URL: redis://redis:6379/0
      MILLSTAB_STORE_URL: redis://redis:6379/0
    depends_on:
      redis:
        condition: service_healthy
    deploy:
      replicas: 2

  prometheus:
    image: prom/prometheus:v2.53.0
    profiles: ["monitoring"]
    command: ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus"]
    configs:
      - source: prometheus-config
        target: /etc/prometheus/prometheus.yml
    ports:
      - "127.0.0.1:9090:9090"
    volumes:
      - prometheus-data:/prometheus
    depends_on:
      - api

configs:
  prometheus-config:
    content: |
      global:
        scrape_interval: 15s
      scrape_configs:
        - job_name: millstab
          metrics_path: /metrics
          static_configs:
            - targets: ["api:8000"]

volumes:
  redis-data:
  prometheus-data:
