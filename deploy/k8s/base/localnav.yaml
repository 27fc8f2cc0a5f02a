# Local navigation (navi.v1.LocalNav): state lives in one motion-segment stream only.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: localnav
  labels:
    app.kubernetes.io/name: localnav
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: localnav
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: localnav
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
        - name: localnav
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-localnav", "serve"]
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: NAVI_LOCALNAV_LISTEN
              value: "0.0.0.0:50054"
            - name: NAVI_LOCALNAV_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: NAVI_LOCALNAV_MAX_MESSAGE_BYTES
              value: "67108864"
          ports:
            - name: grpc
              containerPort: 50054
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          startupProbe:
            grpc:
              port: 50054
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50054
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50054
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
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
---
apiVersion: v1
kind: Service
metadata:
  name: localnav
  labels:
    app.kubernetes.io/name: localnav
spec:
  selector:
    app.kubernetes.io/name: localnav
  ports:
    - name: grpc
      port: 50054
      targetPort: grpc
      protocol: TCP
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: localnav
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: localnav
  minReplicas: 1
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
