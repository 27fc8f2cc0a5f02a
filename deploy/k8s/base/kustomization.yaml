# Navi on Kubernetes: the base every overlay builds on (overlays/dev, overlays/scale).
#
#   kubectl apply -k deploy/k8s/overlays/dev
#
# Inner services (Deployment + Service + HorizontalPodAutoscaler each, gRPC health
# probes): perception, localnav, place, reasoning, the VLM emulator; the simulator
# (sessions live in its memory: fixed replicas, no autoscaler). Orchestrator workers
# (`navi worker` over every sweep in Postgres) scale with KEDA on the job queue.
# Postgres and Redis are not part of the base: the `navi-database` Secret and the
# `navi-env` ConfigMap name them (the dev overlay runs both in the namespace).
# Overlays may change replicas, resources, autoscaling, images and the `navi-env`
# ConfigMap, never commands or env (crates/navi-cli/tests/integration/deploy_config.rs checks
# every command, variable and port of this base against the binaries).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: navi
labels:
  - pairs:
      app.kubernetes.io/part-of: navi
resources:
  - namespace.yaml
  - config.yaml
  - secrets.yaml
  - sim.yaml
  - perception.yaml
  - localnav.yaml
  - place.yaml
  - reasoning.yaml
  - vlm-emulator.yaml
  - worker.yaml
  - keda.yaml
  - network-policies.yaml
images:
  - name: navi
    newName: navi
    newTag: local
