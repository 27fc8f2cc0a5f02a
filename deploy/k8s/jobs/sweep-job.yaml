# A sweep as a Job: episodes x backbones x hop budgets, queued in Postgres, worked on
# here (--workers 2) and by every navi-worker replica KEDA starts for the queue; the
# Job ends when the sweep is finished and prints the SR / OSR / NE / SPL table
# (kubectl logs). Not part of the kustomization (a Job is created once, not kept in
# sync): edit the arguments and
#
#   kubectl -n navi create -f deploy/k8s/jobs/sweep-job.yaml
#   kubectl -n navi logs -f job/<name printed above>
#
# backoffLimit 0: a retried pod would queue a second sweep; the jobs of this one are
# finished by the workers even if this pod dies. `navi report SWEEP_ID` (any pod with
# the navi-database Secret) writes the report again from the store.
apiVersion: batch/v1
kind: Job
metadata:
  generateName: navi-sweep-
  namespace: navi
  labels:
    app.kubernetes.io/name: navi-sweep
    app.kubernetes.io/component: orchestrator
    app.kubernetes.io/part-of: navi
spec:
  backoffLimit: 0
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: navi-sweep
        app.kubernetes.io/component: orchestrator
        navi.dev/orchestrator: "true"
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: sweep
          image: navi:local
          imagePullPolicy: IfNotPresent
          command: ["navi"]
          args:
            - "sweep"
            - "--cluster"
            - "environment=http://sim:50061,reasoning=http://reasoning:50056,localnav=http://localnav:50054,place=http://place:50064,perception=http://perception:50052"
            - "--split"
            - "val_unseen"
            - "--limit"
            - "100"
            - "--backbones"
            - "emulator,navi-rules"
            - "--hops"
            - "0,1,2,3"
            - "--workers"
            - "2"
            - "--label"
            - "k8s sweep"
            - "--report-dir"
            - "/app/.navi/reports"
          envFrom:
            - configMapRef:
                name: navi-env
          env:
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
            - name: reports
              mountPath: /app/.navi
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: reports
          emptyDir: {}
        - name: tmp
          emptyDir: {}
