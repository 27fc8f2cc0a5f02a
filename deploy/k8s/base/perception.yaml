# Perception (navi.v1.Perception) with the shipped navi-seg model from the image.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: perception
  labels:
    app.kubernetes.io/name: perception
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: perception
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: perception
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
        - name: perception
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-perception", "serve"]
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: NAVI_PERCEPTION_LISTEN
              value: "0.0.0.0:50052"
            - name: NAVI_PERCEPTION_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: NAVI_PERCEPTION_MAX_MESSAGE_BYTES
              value: "67108864"
            - name: NAVI_PERCEPTION_MODEL_DIR
              value: "/app/assets/navi-seg"
            - name: NAVI_PERCEPTION_WORKERS
              value: "2"
            - name: NAVI_PERCEPTION_INTRA_THREADS
              value: "1"
          ports:
            - name: grpc
              containerPort: 50052
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          startupProbe:
            grpc:
              port: 50052
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50052
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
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
  name: perception
  labels:
    app.kubernetes.io/name: perception
spec:
  selector:
    app.kubernetes.io/name: perception
  ports:
    - name: grpc
      port: 50052
      targetPort: grpc
      protocol: TCP
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: perception
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: perception
  minReplicas: 1
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
