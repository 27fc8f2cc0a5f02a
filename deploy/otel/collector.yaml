# OpenTelemetry collector of the compose stack (and the model for a cluster's).
# In: OTLP/gRPC traces from every Navi service (NAVI_OTLP_ENDPOINT=http://otel-collector:4317).
# Out: the traces to Jaeger, and request-rate / latency metrics derived from the
# spans (the spanmetrics connector) for Prometheus to scrape on :8889. The Navi
# binaries export traces only; these span metrics are their metrics.
receivers:
  otlp:
    protocols:
      grpc:
        endpoint: 0.0.0.0:4317

processors:
  batch:
    timeout: 2s
  memory_limiter:
    check_interval: 1s
    limit_mib: 256

connectors:
  spanmetrics:
    histogram:
      explicit:
        buckets: [1ms, 5ms, 10ms, 25ms, 50ms, 100ms, 250ms, 500ms, 1s, 2.5s, 5s, 10s, 30s]
    # `rpc` is the gRPC method on every server span of the Navi runner.
    dimensions:
      - name: rpc
    metrics_flush_interval: 15s

exporters:
  otlp/jaeger:
    endpoint: jaeger:4317
    tls:
      insecure: true
  prometheus:
    endpoint: 0.0.0.0:8889
    resource_to_telemetry_conversion:
      enabled: false

extensions:
  health_check:
    endpoint: 0.0.0.0:13133

service:
  extensions: [health_check]
  pipelines:
    traces:
      receivers: [otlp]
      processors: [memory_limiter, batch]
      exporters: [otlp/jaeger, spanmetrics]
    metrics:
      receivers: [spanmetrics]
      processors: [memory_limiter, batch]
      exporters: [prometheus]
