# EXAMPLE ONLY: the database URL and the trial PostgreSQL's password, with a placeholder.
# Before the first `kubectl apply -k`, replace both "change-me" with one strong password (the
# same in both keys), or remove this file from kustomization.yaml and create the Secret
# yourself, keeping it out of version control:
#
#   kubectl create namespace trackplan
#   kubectl -n trackplan create secret generic trackplan-db \
#     --from-literal=postgres-password="$PW" \
#     --from-literal=url="postgresql://trackplan:$PW@trackplan-postgres:5432/trackplan"
#
# With a managed database, `url` is its URL (postgresql://user:password@host:5432/db, with
# ?sslmode=require where it needs TLS) and `postgres-password` is unused.
apiVersion: v1
kind: Secret
metadata:
  name: trackplan-db
  labels:
    app.kubernetes.io/name: trackplan
type: Opaque
stringData:
  postgres-password: change-me
  url: postgresql://trackplan:change-me@trackplan-postgres:5432/trackplan
