# Orchestrator workers: `navi worker` without --sweep claims jobs of every unfinished
# sweep in the store (Postgres: navi-database/url, read as NAVI_DATABASE_URL), runs
# them through the inner services, heartbeats its leases, and on SIGTERM hands the
# jobs in flight back to the queue (another worker resumes them from their last
# committed cycle). KEDA (keda.yaml) sets the replica count from the queue.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: navi-worker
  labels:
    app.kubernetes.io/name: navi-worker
    app.kubernetes.io/component: orchestrator
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: navi-worker
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: navi-worker
        app.kubernetes.io/component: orchestrator
        navi.dev/orchestrator: "true"
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # Long enough to hand the jobs in flight back (the lease would expire anyway).
      terminationGracePeriodSeconds: 60
      containers:
        - name: worker
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi"]
          args:
            - "worker"
            - "--cluster"
            - "environment=http://sim:50061,reasoning=http://reasoning:50056,localnav=http://localnav:50054,place=http://place:50064,perception=http://perception:50052"
            - "--concurrency"
            - "4"
            - "--worker-id"
            - "$(POD_NAME)"
            - "--metrics-listen"
            - "0.0.0.0:9464"
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: NAVI_DATABASE_URL
              valueFrom:
                secretKeyRef:
                  name: navi-database
                  key: url
          resources:
            requests:
              cpu: "250m"
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir: {}
