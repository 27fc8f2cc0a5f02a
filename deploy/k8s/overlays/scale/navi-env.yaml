# Shared NAVI_* globals at scale: traces to the cluster's OpenTelemetry collector
# (deploy/otel/collector.yaml is a starting point for its configuration), and the
# managed Redis. Globals only: the deploy test checks these names.
apiVersion: v1
kind: ConfigMap
metadata:
  name: navi-env
data:
  NAVI_OTLP_ENDPOINT: "http://otel-collector.observability.svc.cluster.local:4317"
  NAVI_REDIS_URL: "redis://redis.cache.svc.cluster.local:6379"
