# Sweeps at scale: several simulator replicas, wide autoscaling bounds for the
# stateless services and the workers, bigger perception pods, traces to a collector.
# Postgres and Redis are external (managed): create the navi-database Secret with
# their URL (see base/secrets.yaml) and set NAVI_REDIS_URL below.
#
#   kubectl apply -k deploy/k8s/overlays/scale
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
images:
  - name: navi
    newName: registry.example.com/navi
    newTag: "0.1.0"
patches:
  - path: navi-env.yaml
  - target:
      kind: Deployment
      name: sim
    patch: |-
      - op: replace
        path: /spec/replicas
        value: 4
  - target:
      kind: HorizontalPodAutoscaler
    patch: |-
      - op: replace
        path: /spec/minReplicas
        value: 2
      - op: replace
        path: /spec/maxReplicas
        value: 20
  - target:
      kind: ScaledObject
      name: navi-worker
    patch: |-
      - op: replace
        path: /spec/maxReplicaCount
        value: 50
  - target:
      kind: Deployment
      name: perception
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/resources
        value:
          requests: {cpu: "2", memory: 2Gi}
          limits: {cpu: "4", memory: 4Gi}
