# trackplan with API keys (tenants): `kubectl apply -k deploy/k8s/api-keys` instead of
# `kubectl apply -k deploy/k8s`. Everything of deploy/k8s, plus the keys file mounted from the
# Secret trackplan-api-keys and TRACKPLAN_API_KEYS_FILE pointing at it; /v1 then needs
# `Authorization: Bearer <key>` and each key's tenant sees only its own maps and plans.
#
# The Secret holds one file, `keys`: one `<tenant> <key>` line per key (README "Tenants").
# Create it first, from a file kept out of version control:
#   kubectl create namespace trackplan
#   kubectl -n trackplan create secret generic trackplan-api-keys --from-file=keys=./api-keys.txt
# The service reads the file at start: after changing the Secret, restart the pods
#   kubectl -n trackplan rollout restart deployment/trackplan
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../

patches:
  - path: deployment-api-keys.yaml
