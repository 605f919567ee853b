# Distributed mode: Redis broker (AOF persistence), the API, and scalable workers:
#   docker compose up --scale worker=4
# The job store is SQLite in the shared volume millstab-data (API and workers on one Docker host).
services:
  redis:
    image: redis:7-alpine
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
      MILLSTAB_DATA_DIR: /data
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - millstab-data:/data
    depends_on:
      redis:
        condition: service_healthy

  worker:
    build: .
    command: ["millstab", "worker", "--concurrency", "1"]
    environment:
      MILLSTAB_BROKER_URL: redis://redis:6379/0
      MILLSTAB_DATA_DIR: /data
    volumes:
      - millstab-data:/data
    depends_on:
      redis:
        condition: service_healthy
    deploy:
      replicas: 2

volumes:
  redis-data:
  millstab-data:
