# The trackplan API: stateless replicas (maps, zones and plans live in PostgreSQL; each replica
# computes and caches its own costmaps), scaled by hpa.yaml, kept available by pdb.yaml.
#
# Resources, from the settings in configmap.yaml (app/settings.py derives the same numbers):
#   memory: the service process and the system are given 1 GiB (settings.RESERVED_MEMORY), and
#     each worker its budget, TRACKPLAN_WORKER_MEMORY, with 10 % headroom (the same 0.9 the
#     service uses when it derives a budget from the container's limit):
#       limit = 1 GiB + TRACKPLAN_WORKERS x TRACKPLAN_WORKER_MEMORY / 0.9
#             = 1024 MiB + 2 x 900 MiB / 0.9 = 1024 MiB + 2000 MiB = 3024 MiB
#     so a pod without TRACKPLAN_WORKER_MEMORY would derive 900 MiB per worker from this limit
#     all the same. The request equals the limit: a pod is never placed where its workers'
#     budgets do not fit (an OOM kill would lose every solve in flight).
#   cpu: a solve keeps one core busy, so one core per worker, plus a quarter core for the
#     service process (HTTP, JSON, the event loop):
#       request = 2 x 1000m + 250m = 2250m
#     and the limit lets the service process take a whole core next to busy workers, no more,
#     so a burst on one pod cannot starve its neighbours: limit = 2 x 1000m + 1000m = 3.
#
# Shutdown: on deletion Kubernetes runs preStop (5 s, while the endpoint is removed from the
# Service everywhere), then sends SIGTERM: the service drains (/readyz 503, running solves
# finish, waiting ones get 503) for at most TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT (35 s, longer
# than TRACKPLAN_REQUEST_TIMEOUT, 30 s) and exits. terminationGracePeriodSeconds must outlast
# both: 5 s + 35 s = 40 s < 50 s; the 10 s left are for stopping the workers and closing the
# store. Only past it does the kubelet SIGKILL.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: trackplan
  labels:
    app.kubernetes.io/name: trackplan
    app.kubernetes.io/component: api
spec:
  # No `replicas`: hpa.yaml owns the count (re-applying the manifests must not reset it).
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: trackplan
      app.kubernetes.io/component: api
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: trackplan
        app.kubernetes.io/component: api
    spec:
      terminationGracePeriodSeconds: 50
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001  # mounted Secrets (api-keys/) readable by the service's group
        seccompProfile:
          type: RuntimeDefault
      # Replicas on different nodes where there are several.
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: trackplan
              app.kubernetes.io/component: api
      containers:
        - name: trackplan
          image: trackplan
          imagePullPolicy: IfNotPresent
          args: ["trackplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
          envFrom:
            - configMapRef:
                name: trackplan-settings
          env:
            - name: TRACKPLAN_DB
              valueFrom:
                secretKeyRef:
                  name: trackplan-db
                  key: url
          resources:
            requests:
              cpu: 2250m
              memory: 3024Mi
            limits:
              cpu: "3"
              memory: 3024Mi
          # The process imports numba and CasADi before it listens: up to 2 min to answer.
          startupProbe:
            httpGet:
              path: /livez
              port: http
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 60
          # /livez answers as long as the event loop runs (solves run in worker processes).
          livenessProbe:
            httpGet:
              path: /livez
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # /readyz: 200 once every worker is warmed, 503 while warming or draining.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 1
            successThreshold: 1
          lifecycle:
            preStop:
              exec:
                command: ["sleep", "5"]
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
