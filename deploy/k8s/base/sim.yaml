# The simulator (navi.v1.Environment + navi.v1.Evaluator). Sessions live in its memory and a
# client's HTTP/2 connection stays on one pod, so it has a fixed replica count (set
# by the overlay) and no autoscaler: scaling it down would end open episodes.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: sim
  labels:
    app.kubernetes.io/name: sim
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: sim
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: sim
        app.kubernetes.io/component: inner
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      terminationGracePeriodSeconds: 30
      containers:
        - name: sim
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-sim", "serve"]
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: NAVI_SIM_LISTEN
              value: "0.0.0.0:50061"
            - name: NAVI_SIM_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: NAVI_SIM_MAX_MESSAGE_BYTES
              value: "67108864"
            - name: NAVI_SIM_MAX_SESSIONS
              value: "512"
          ports:
            - name: grpc
              containerPort: 50061
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          startupProbe:
            grpc:
              port: 50061
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50061
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50061
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "500m"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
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
---
apiVersion: v1
kind: Service
metadata:
  name: sim
  labels:
    app.kubernetes.io/name: sim
spec:
  selector:
    app.kubernetes.io/name: sim
  ports:
    - name: grpc
      port: 50061
      targetPort: grpc
      protocol: TCP
