# Prometheus of the compose stack. Every Navi service serves /metrics on port 9464
# (NAVI_<S>_METRICS_LISTEN; the worker's --metrics-listen), the VLM emulator on its
# HTTP port; the OpenTelemetry collector adds span metrics on otel-collector:8889.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

scrape_configs:
  - job_name: navi
    static_configs:
      - targets: ["sim:9464", "perception:9464", "localnav:9464", "place:9464", "reasoning:9464", "worker:9464"]
  - job_name: navi-vlm-emulator
    static_configs:
      - targets: ["vlm-emulator:8088"]
  - job_name: otel-collector-spanmetrics
    static_configs:
      - targets: ["otel-collector:8889"]
  - job_name: prometheus
    static_configs:
      - targets: ["127.0.0.1:9090"]
