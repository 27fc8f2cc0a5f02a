# Reasoning (navi.v1.Reasoning): navi-rules built in, the VLM emulator as backbone
# `emulator`. A real backbone: NAVI_REASONING_BACKBONES=emulator,qwen-plus plus
# NAVI_BACKBONE_QWEN_PLUS_{BASE_URL,MODEL,API_KEY_ENV=DASHSCOPE_API_KEY}; the key comes
# from the navi-backbones Secret (secrets.yaml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: reasoning
  labels:
    app.kubernetes.io/name: reasoning
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: reasoning
  template:
    metadata:
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
      labels:
        app.kubernetes.io/name: reasoning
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
        - name: reasoning
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-reasoning"]
          envFrom:
            - configMapRef:
                name: navi-env
            - secretRef:
                name: navi-backbones
                optional: true
          env:
            - name: NAVI_REASONING_LISTEN
              value: "0.0.0.0:50056"
            - name: NAVI_REASONING_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: NAVI_REASONING_MAX_MESSAGE_BYTES
              value: "67108864"
            - name: NAVI_REASONING_PERCEPTION_URL
              value: "http://perception:50052"
            - name: NAVI_REASONING_BACKBONES
              value: "emulator"
            - name: NAVI_BACKBONE_EMULATOR_KIND
              value: "openai"
            - name: NAVI_BACKBONE_EMULATOR_BASE_URL
              value: "http://vlm-emulator:8088/v1"
            - name: NAVI_BACKBONE_EMULATOR_MODEL
              value: "navi-vlm-emulator-r8"
          ports:
            - name: grpc
              containerPort: 50056
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          startupProbe:
            grpc:
              port: 50056
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50056
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50056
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
  name: reasoning
  labels:
    app.kubernetes.io/name: reasoning
spec:
  selector:
    app.kubernetes.io/name: reasoning
  ports:
    - name: grpc
      port: 50056
      targetPort: grpc
      protocol: TCP
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: reasoning
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: reasoning
  minReplicas: 1
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
