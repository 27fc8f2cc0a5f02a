# Provisioned at Grafana's start (compose mounts deploy/grafana/provisioning).
apiVersion: 1
datasources:
  - name: Prometheus
    uid: navi-prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
  - name: Jaeger
    uid: navi-jaeger
    type: jaeger
    access: proxy
    url: http://jaeger:16686
