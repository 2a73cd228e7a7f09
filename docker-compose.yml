# trackplan with Docker Compose.
#
#   docker compose up -d                  one service on 127.0.0.1:8000, maps in the volume
#   docker compose --profile scale up -d  three replicas behind nginx on 127.0.0.1:8080,
#                                         sharing the same map store (SQLite WAL on one host)
#
# stop_grace_period (45 s) is longer than TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT (35 s), which is
# longer than the longest solve TRACKPLAN_REQUEST_TIMEOUT lets run (30 s): on `docker compose
# stop` in-flight plans finish before the container is killed.

x-trackplan: &trackplan
  build: .
  image: trackplan:0.1.0
  environment: &trackplan-env
    TRACKPLAN_DB: /data/trackplan.db
    TRACKPLAN_WORKERS: "2"
    TRACKPLAN_QUEUE_LIMIT: "8"
    TRACKPLAN_REQUEST_TIMEOUT: "30"
    TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT: "35"
    TRACKPLAN_MAX_BODY_BYTES: "33554432"
    TRACKPLAN_LOG_LEVEL: INFO
  volumes:
    - trackplan-data:/data
  healthcheck:
    test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2).status == 200 else 1)"]
    interval: 15s
    timeout: 3s
    retries: 3
    start_period: 60s
  restart: unless-stopped
  stop_grace_period: 45s

services:
  trackplan:
    <<: *trackplan
    ports:
      - "127.0.0.1:8000:8000"

  # `--profile scale`: how a site grows past one process. Each replica runs its own worker
  # pool; all share the map store file on the named volume (busy_timeout serialises writers).
  replica:
    <<: *trackplan
    profiles: ["scale"]
    deploy:
      replicas: 3

  nginx:
    image: nginx:1.27-alpine
    profiles: ["scale"]
    depends_on:
      replica:
        condition: service_healthy
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/livez"]
      interval: 15s
      timeout: 3s
      retries: 3

volumes:
  trackplan-data: {}
