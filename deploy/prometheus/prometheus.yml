# Prometheus of the compose stack. The Navi services export traces (OTLP) only; the
# OpenTelemetry collector turns them into span metrics (calls, errors and latency per
# service and gRPC method) on otel-collector:8889, which is what is scraped here.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

scrape_configs:
  - job_name: otel-collector-spanmetrics
    static_configs:
      - targets: ["otel-collector:8889"]
  - job_name: prometheus
    static_configs:
      - targets: ["127.0.0.1:9090"]
