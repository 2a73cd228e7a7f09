# Replicas follow CPU: the work is CPU-bound solves in the worker processes, so CPU use over
# the request (deployment.yaml: one core per worker) is the load. 70 % leaves room for a burst
# while a new pod warms up (its /readyz turns 200 once its workers are warmed).
#
# Database connections grow with the replicas: (maxReplicas + 1 surge pod) x the connections one
# pod may open (configmap.yaml: 12) stays below the server's max_connections (default 100).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: trackplan
  labels:
    app.kubernetes.io/name: trackplan
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: trackplan
  minReplicas: 2
  maxReplicas: 6
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      # A solve lasts up to TRACKPLAN_REQUEST_TIMEOUT; do not flap on short lulls.
      stabilizationWindowSeconds: 300
