# KEDA scales the workers on the Postgres job queue (needs KEDA installed: these are
# its CRDs). The query counts the jobs that still need a worker: queued ones and
# running ones (a running job whose worker died is claimed again when its lease
# expires, so it keeps a worker around). Table and columns: migrations/0002_store.sql
# (`jobs.status` in queued | running | done | failed); the deploy test runs this query
# against a freshly migrated database. One replica per 4 such jobs (the worker's
# --concurrency); none when the queue is empty.
apiVersion: keda.sh/v1alpha1
kind: TriggerAuthentication
metadata:
  name: navi-postgres
spec:
  secretTargetRef:
    - parameter: connection
      name: navi-database
      key: url
---
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: navi-worker
spec:
  scaleTargetRef:
    name: navi-worker
  pollingInterval: 15
  # Scale-down waits this long after the queue empties (seconds).
  cooldownPeriod: 120
  minReplicaCount: 0
  maxReplicaCount: 10
  triggers:
    - type: postgresql
      metadata:
        query: "SELECT count(*) FROM jobs WHERE status IN ('queued', 'running')"
        targetQueryValue: "4"
        activationTargetQueryValue: "0"
      authenticationRef:
        name: navi-postgres
