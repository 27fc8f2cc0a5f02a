# Navi on one machine with Docker Compose.
#
#   docker compose up -d postgres redis      # only the infrastructure that
#                                            # `bash tools/dev.sh test` expects on 127.0.0.1
#   docker compose up -d --build --wait      # the whole cluster (image: deploy/docker/Dockerfile)
#   docker compose run --rm demo-sweep       # a sweep through it: prints the result table
#
# Every Navi service runs as its own container from the one image, configured by
# NAVI_* variables (a misspelt or misplaced one stops the service at start;
# crates/navi-cli/tests/integration/deploy_config.rs checks every command, variable and port
# here against the real binaries). Telemetry: the services send OTLP traces to the
# OpenTelemetry collector, which forwards them to Jaeger (UI: http://127.0.0.1:16686)
# and turns them into request-rate and latency metrics for Prometheus
# (http://127.0.0.1:9090) and Grafana (http://127.0.0.1:3000, dashboard "Navi").
# Only the UIs, Postgres and Redis are published, on 127.0.0.1.
name: navi

x-navi-build: &navi-build
  context: .
  dockerfile: deploy/docker/Dockerfile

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

  # --- telemetry -------------------------------------------------------------------

  otel-collector:
    image: otel/opentelemetry-collector-contrib:0.115.1
    command: ["--config=/etc/otelcol/collector.yaml"]
    volumes:
      - ./deploy/otel/collector.yaml:/etc/otelcol/collector.yaml:ro
    expose:
      - "4317"   # OTLP/gRPC from the services
      - "8889"   # span metrics for Prometheus
    depends_on:
      - jaeger
    # The image has no shell or client to run a health check with: dependants wait
    # for it to start only (a trace exporter retries, and never blocks a service).

  jaeger:
    image: jaegertracing/all-in-one:1.64.0
    environment:
      COLLECTOR_OTLP_ENABLED: "true"
    expose:
      - "4317"
    ports:
      - "127.0.0.1:16686:16686"

  prometheus:
    image: prom/prometheus:v2.55.1
    command:
      - "--config.file=/etc/prometheus/prometheus.yml"
      - "--storage.tsdb.retention.time=2d"
    volumes:
      - ./deploy/prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      - otel-collector
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 5s
      timeout: 3s
      retries: 20

  grafana:
    image: grafana/grafana:11.3.1
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: "Viewer"
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/navi.json
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      prometheus:
        condition: service_healthy

  # --- Navi services (one image, one binary each) ----------------------------------

  sim:
    image: navi:local
    build: *navi-build
    command: ["navi-sim", "serve"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_SIM_LISTEN: "0.0.0.0:50061"
      NAVI_SIM_METRICS_LISTEN: "0.0.0.0:9464"
      NAVI_SIM_MAX_MESSAGE_BYTES: "67108864"
      NAVI_SIM_MAX_SESSIONS: "512"
    expose:
      - "50061"
    healthcheck:
      test: ["CMD", "navi", "health", "127.0.0.1:50061"]
      interval: 5s
      timeout: 3s
      start_period: 30s
      retries: 20
    depends_on:
      otel-collector:
        condition: service_started

  perception:
    image: navi:local
    build: *navi-build
    command: ["navi-perception", "serve"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_PERCEPTION_LISTEN: "0.0.0.0:50052"
      NAVI_PERCEPTION_METRICS_LISTEN: "0.0.0.0:9464"
      NAVI_PERCEPTION_MAX_MESSAGE_BYTES: "67108864"
      NAVI_PERCEPTION_MODEL_DIR: "/app/assets/navi-seg"
      NAVI_PERCEPTION_WORKERS: "2"
      NAVI_PERCEPTION_INTRA_THREADS: "1"
    expose:
      - "50052"
    healthcheck:
      test: ["CMD", "navi", "health", "127.0.0.1:50052"]
      interval: 5s
      timeout: 3s
      start_period: 60s
      retries: 20
    depends_on:
      otel-collector:
        condition: service_started

  localnav:
    image: navi:local
    build: *navi-build
    command: ["navi-localnav", "serve"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_LOCALNAV_LISTEN: "0.0.0.0:50054"
      NAVI_LOCALNAV_METRICS_LISTEN: "0.0.0.0:9464"
      NAVI_LOCALNAV_MAX_MESSAGE_BYTES: "67108864"
    expose:
      - "50054"
    healthcheck:
      test: ["CMD", "navi", "health", "127.0.0.1:50054"]
      interval: 5s
      timeout: 3s
      start_period: 30s
      retries: 20
    depends_on:
      otel-collector:
        condition: service_started

  place:
    image: navi:local
    build: *navi-build
    command: ["navi-place"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_REDIS_URL: "redis://redis:6379"
      NAVI_PLACE_LISTEN: "0.0.0.0:50064"
      NAVI_PLACE_METRICS_LISTEN: "0.0.0.0:9464"
      NAVI_PLACE_MAX_MESSAGE_BYTES: "67108864"
    expose:
      - "50064"
    healthcheck:
      test: ["CMD", "navi", "health", "127.0.0.1:50064"]
      interval: 5s
      timeout: 3s
      start_period: 30s
      retries: 20
    depends_on:
      redis:
        condition: service_healthy
      otel-collector:
        condition: service_started

  # The OpenAI chat-completions emulator: navi-rules grounded in perception, the
  # backbone named `emulator` below (no API key, no GPU).
  vlm-emulator:
    image: navi:local
    build: *navi-build
    command: ["navi-vlm-emulator"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_EMULATOR_LISTEN: "0.0.0.0:8088"
      NAVI_EMULATOR_LATENCY_SCALE: "0"
      NAVI_EMULATOR_PERCEPTION_URL: "http://perception:50052"
    expose:
      - "8088"
    healthcheck:
      test: ["CMD", "navi", "health", "--http", "127.0.0.1:8088"]
      interval: 5s
      timeout: 3s
      start_period: 10s
      retries: 20
    depends_on:
      perception:
        condition: service_healthy
      otel-collector:
        condition: service_started

  reasoning:
    image: navi:local
    build: *navi-build
    command: ["navi-reasoning"]
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_REDIS_URL: "redis://redis:6379"
      NAVI_REASONING_LISTEN: "0.0.0.0:50056"
      NAVI_REASONING_METRICS_LISTEN: "0.0.0.0:9464"
      NAVI_REASONING_MAX_MESSAGE_BYTES: "67108864"
      NAVI_REASONING_PERCEPTION_URL: "http://perception:50052"
      NAVI_REASONING_BACKBONES: "emulator"
      NAVI_BACKBONE_EMULATOR_KIND: "openai"
      NAVI_BACKBONE_EMULATOR_BASE_URL: "http://vlm-emulator:8088/v1"
      NAVI_BACKBONE_EMULATOR_MODEL: "navi-vlm-emulator-r8"
    expose:
      - "50056"
    healthcheck:
      test: ["CMD", "navi", "health", "127.0.0.1:50056"]
      interval: 5s
      timeout: 3s
      start_period: 30s
      retries: 20
    depends_on:
      redis:
        condition: service_healthy
      perception:
        condition: service_healthy
      vlm-emulator:
        condition: service_healthy
      otel-collector:
        condition: service_started

  # The orchestrator's long-running worker: claims jobs of every unfinished sweep in
  # Postgres (`navi worker` without --sweep); `docker compose up --scale worker=3`.
  worker:
    image: navi:local
    build: *navi-build
    command:
      - "navi"
      - "worker"
      - "--cluster"
      - "environment=http://sim:50061,reasoning=http://reasoning:50056,localnav=http://localnav:50054,place=http://place:50064,perception=http://perception:50052"
      - "--concurrency"
      - "4"
      - "--metrics-listen"
      - "0.0.0.0:9464"
    environment:
      NAVI_LOG: "info"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      # the store (--store reads it): the compose Postgres
      NAVI_DATABASE_URL: "postgres://postgres:postgres@postgres:5432/postgres"
    healthcheck:
      disable: true
    depends_on: &cluster-ready
      postgres:
        condition: service_healthy
      sim:
        condition: service_healthy
      perception:
        condition: service_healthy
      localnav:
        condition: service_healthy
      place:
        condition: service_healthy
      reasoning:
        condition: service_healthy
      otel-collector:
        condition: service_started

  # One-shot: a small sweep (5 val_unseen episodes x backbones emulator, navi-rules x
  # hop budgets 0, 1) through the running cluster, shared with the worker above;
  # prints the SR / OSR / NE / SPL table. `docker compose run --rm demo-sweep`.
  demo-sweep:
    image: navi:local
    build: *navi-build
    profiles: ["demo"]
    command:
      - "navi"
      - "sweep"
      - "--cluster"
      - "environment=http://sim:50061,reasoning=http://reasoning:50056,localnav=http://localnav:50054,place=http://place:50064,perception=http://perception:50052"
      - "--split"
      - "val_unseen"
      - "--limit"
      - "5"
      - "--backbones"
      - "emulator,navi-rules"
      - "--hops"
      - "0,1"
      - "--workers"
      - "4"
      - "--label"
      - "compose demo sweep"
    environment:
      NAVI_LOG: "warn"
      NAVI_OTLP_ENDPOINT: "http://otel-collector:4317"
      NAVI_DATABASE_URL: "postgres://postgres:postgres@postgres:5432/postgres"
    healthcheck:
      disable: true
    depends_on: *cluster-ready
