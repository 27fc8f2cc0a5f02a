# Who may talk to whom. Ingress is denied to every pod of the namespace unless a
# policy below admits it: the inner services accept only the orchestrator's pods
# (label navi.dev/orchestrator=true: the workers and sweep Jobs), plus the two
# calls the services make to each other (reasoning and the VLM emulator ask
# perception for evidence; reasoning calls the emulator as its `emulator` backbone).
# From outside the namespace only the API is reachable: pods labelled
# navi.dev/expose=api. No such pod exists yet (the missions API, `navi serve`, is
# not deployed by these manifests), so nothing is exposed. Egress is left open
# (Postgres, Redis, a trace collector and external VLM endpoints live elsewhere).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: default-deny-ingress
spec:
  podSelector: {}
  policyTypes: ["Ingress"]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: sim-from-orchestrator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: sim
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              navi.dev/orchestrator: "true"
      ports:
        - port: 50061
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: localnav-from-orchestrator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: localnav
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              navi.dev/orchestrator: "true"
      ports:
        - port: 50054
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: place-from-orchestrator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: place
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              navi.dev/orchestrator: "true"
      ports:
        - port: 50064
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: reasoning-from-orchestrator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: reasoning
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              navi.dev/orchestrator: "true"
      ports:
        - port: 50056
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: perception-from-orchestrator-and-reasoning
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: perception
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              navi.dev/orchestrator: "true"
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: reasoning
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: vlm-emulator
      ports:
        - port: 50052
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: vlm-emulator-from-reasoning
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: vlm-emulator
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: reasoning
      ports:
        - port: 8088
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: api-from-anywhere
spec:
  podSelector:
    matchLabels:
      navi.dev/expose: api
  policyTypes: ["Ingress"]
  ingress:
    - {}
---
# Prometheus (in a namespace named `monitoring`) scrapes /metrics on port 9464 of
# every Navi pod; nothing else reaches that port.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: metrics-from-monitoring
spec:
  podSelector: {}
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: 9464
          protocol: TCP
