# Local infrastructure for development and tests: the Postgres and Redis that
# `bash tools/dev.sh test` expects on 127.0.0.1 (it starts host services when they
# are absent; this file is the container alternative). The service containers, the
# telemetry stack and the demo sweep join this file with deploy/docker.
name: navi

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_PASSWORD: postgres
    ports:
      - "127.0.0.1:5432:5432"
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U postgres"]
      interval: 2s
      timeout: 2s
      retries: 30

  redis:
    image: redis:7
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    ports:
      - "127.0.0.1:6379:6379"
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 2s
      timeout: 2s
      retries: 30
