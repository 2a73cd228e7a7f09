# trackplan on Kubernetes: `kubectl apply -k deploy/k8s` (kustomize is built into kubectl).
#
# Every manifest of this folder is listed here (tests/app/test_deploy.py checks it). For a
# managed PostgreSQL instead of the trial StatefulSet, drop the two postgres-*.yaml entries and
# put the managed database's URL in the Secret (secret.example.yaml says how).
#
# The image: build it from the repository's Dockerfile and push it where the cluster pulls
# from, then point `images:` at it, e.g.
#   kubectl kustomize deploy/k8s  # to look first
#   (cd deploy/k8s && kustomize edit set image trackplan=registry.example/trackplan:0.2.0)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

namespace: trackplan

labels:
  - pairs:
      app.kubernetes.io/part-of: trackplan
    includeSelectors: false

resources:
  - namespace.yaml
  - configmap.yaml
  - secret.example.yaml
  - deployment.yaml
  - service.yaml
  - pdb.yaml
  - hpa.yaml
  - postgres-statefulset.yaml
  - postgres-service.yaml

images:
  - name: trackplan
    newTag: 0.2.0
