# Shared settings of every Navi container (envFrom). Only NAVI_* globals belong here:
# a service refuses another service's variables. NAVI_OTLP_ENDPOINT empty = no trace
# export; point it at a collector (OTLP/gRPC) to get traces.
apiVersion: v1
kind: ConfigMap
metadata:
  name: navi-env
data:
  NAVI_LOG: "info"
  NAVI_LOG_FORMAT: "json"
  NAVI_OTLP_ENDPOINT: ""
  NAVI_REDIS_URL: "redis://redis:6379"
