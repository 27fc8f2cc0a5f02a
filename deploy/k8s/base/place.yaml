# Place association (navi.v1.Place); descriptors cached in Redis (NAVI_REDIS_URL, navi-env).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: place
  labels:
    app.kubernetes.io/name: place
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: place
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: place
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
        - name: place
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-place"]
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: NAVI_PLACE_LISTEN
              value: "0.0.0.0:50064"
            - name: NAVI_PLACE_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: NAVI_PLACE_MAX_MESSAGE_BYTES
              value: "67108864"
          ports:
            - name: grpc
              containerPort: 50064
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          startupProbe:
            grpc:
              port: 50064
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50064
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50064
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "500m"
              memory: 512Mi
            limits:
              cpu: "2"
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
---
apiVersion: v1
kind: Service
metadata:
  name: place
  labels:
    app.kubernetes.io/name: place
spec:
  selector:
    app.kubernetes.io/name: place
  ports:
    - name: grpc
      port: 50064
      targetPort: grpc
      protocol: TCP
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: place
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: place
  minReplicas: 1
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
