# The service's settings (app/settings.py; README "Settings" lists every TRACKPLAN_ variable).
# Each key is a real TRACKPLAN_ setting (tests/app/test_deploy.py checks them against the
# Settings class). TRACKPLAN_DB is not here: it holds the database password, so it comes from
# the Secret (deployment.yaml).
#
# TRACKPLAN_DB_POOL_SIZE bounds each pool of PostgreSQL connections. Every process of a pod
# (the service and each worker) has two, one for maps and one for plans, so a pod opens at most
#   2 x TRACKPLAN_DB_POOL_SIZE x (1 + TRACKPLAN_WORKERS) = 2 x 2 x 3 = 12 connections,
# and hpa.yaml's maxReplicas (6) plus a rolling update's surge pod (1) at most 7 x 12 = 84:
# under PostgreSQL's default max_connections (100, 3 of them kept for superusers).
#
# TRACKPLAN_WORKERS must be set: its default is the core count the process may run on, which
# in a pod is the node's, not the CPU the pod is given. deployment.yaml derives the pod's CPU
# and memory from TRACKPLAN_WORKERS and TRACKPLAN_WORKER_MEMORY; change them together.
apiVersion: v1
kind: ConfigMap
metadata:
  name: trackplan-settings
  labels:
    app.kubernetes.io/name: trackplan
data:
  TRACKPLAN_WORKERS: "2"
  TRACKPLAN_DB_POOL_SIZE: "2"
  TRACKPLAN_WORKER_MEMORY: "900MiB"
  TRACKPLAN_QUEUE_LIMIT: "8"
  TRACKPLAN_REQUEST_TIMEOUT: "30"
  TRACKPLAN_QUEUE_TIMEOUT: "10"
  TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT: "35"
  TRACKPLAN_MAX_BODY_BYTES: "33554432"
  TRACKPLAN_STORE_MAX_BYTES: "10737418240"  # 10 GiB of stored maps
  TRACKPLAN_LOG_LEVEL: "INFO"
