# A voluntary disruption (node drain, cluster upgrade) never takes the last ready replica away.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: trackplan
  labels:
    app.kubernetes.io/name: trackplan
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: trackplan
      app.kubernetes.io/component: api
