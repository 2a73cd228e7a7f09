# The service's settings (app/settings.py; README "Settings" lists every TRACKPLAN_ variable).
# Each key is a real TRACKPLAN_ setting (tests/app/test_deploy.py checks them against the
# Settings class). TRACKPLAN_DB is not here: it holds the database password, so it comes from
# the Secret (deployment.yaml).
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
  TRACKPLAN_WORKER_MEMORY: "900MiB"
  TRACKPLAN_QUEUE_LIMIT: "8"
  TRACKPLAN_REQUEST_TIMEOUT: "30"
  TRACKPLAN_QUEUE_TIMEOUT: "10"
  TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT: "35"
  TRACKPLAN_MAX_BODY_BYTES: "33554432"
  TRACKPLAN_STORE_MAX_BYTES: "10737418240"  # 10 GiB of stored maps
  TRACKPLAN_LOG_LEVEL: "INFO"
