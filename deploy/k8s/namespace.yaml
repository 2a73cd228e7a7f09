# Everything of trackplan in its own namespace (kustomization.yaml sets it on every object).
apiVersion: v1
kind: Namespace
metadata:
  name: trackplan
