# A laptop or CI cluster (kind, minikube, k3d): one replica of everything, small
# autoscaling bounds, and Postgres + Redis in the namespace (ephemeral: emptyDir).
# Needs the image loaded into the cluster (`kind load docker-image navi:local`) and
# KEDA installed for the worker autoscaling (keda.yaml of the base).
#
#   kubectl apply -k deploy/k8s/overlays/dev
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
  - postgres.yaml
  - redis.yaml
patches:
  - path: database-secret.yaml
  - target:
      kind: HorizontalPodAutoscaler
    patch: |-
      - op: replace
        path: /spec/maxReplicas
        value: 2
  - target:
      kind: ScaledObject
      name: navi-worker
    patch: |-
      - op: replace
        path: /spec/maxReplicaCount
        value: 2
  - target:
      kind: Deployment
      name: perception
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/resources
        value:
          requests: {cpu: "250m", memory: 512Mi}
          limits: {cpu: "1", memory: 1Gi}
