# The OpenAI-compatible VLM emulator (HTTP, /healthz): navi-rules grounded in perception.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vlm-emulator
  labels:
    app.kubernetes.io/name: vlm-emulator
    app.kubernetes.io/component: inner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: vlm-emulator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vlm-emulator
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
        - name: vlm-emulator
          image: navi
          imagePullPolicy: IfNotPresent
          command: ["navi-vlm-emulator"]
          envFrom:
            - configMapRef:
                name: navi-env
          env:
            - name: NAVI_EMULATOR_LISTEN
              value: "0.0.0.0:8088"
            - name: NAVI_EMULATOR_LATENCY_SCALE
              value: "0"
            - name: NAVI_EMULATOR_PERCEPTION_URL
              value: "http://perception:50052"
          ports:
            - name: http
              containerPort: 8088
              protocol: TCP
          startupProbe:
            httpGet:
              path: /healthz
              port: 8088
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            httpGet:
              path: /healthz
              port: 8088
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: 8088
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: "250m"
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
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
  name: vlm-emulator
  labels:
    app.kubernetes.io/name: vlm-emulator
spec:
  selector:
    app.kubernetes.io/name: vlm-emulator
  ports:
    - name: http
      port: 8088
      targetPort: http
      protocol: TCP
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: vlm-emulator
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: vlm-emulator
  minReplicas: 1
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
