# trackplan with Docker Compose.
#
#   docker compose up -d                  one service on 127.0.0.1:8000, maps in the volume
#   docker compose --profile scale up -d  three replicas behind nginx on 127.0.0.1:8080,
#                                         sharing the same map store (SQLite WAL on one host)
#   docker compose --profile postgres up -d
#                                         two replicas on a PostgreSQL store behind nginx on
#                                         127.0.0.1:8081 (what deploy/k8s runs, on one host)
#
# stop_grace_period (45 s) is longer than TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT (35 s), which is
# longer than the longest solve TRACKPLAN_REQUEST_TIMEOUT lets run (30 s): on `docker compose
# stop` in-flight plans finish before the container is killed.

x-trackplan: &trackplan
  build: .
  image: trackplan:0.2.0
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

  # `--profile postgres`: the store in PostgreSQL, as on Kubernetes (deploy/k8s), so replicas
  # need not share a file. The password is TRACKPLAN_POSTGRES_PASSWORD from the environment
  # (or an .env file beside this one); its default suits a trial on one machine only, where
  # PostgreSQL is reachable from the profile's own network alone (no published port).
  postgres:
    image: postgres:15
    profiles: ["postgres"]
    environment:
      POSTGRES_USER: trackplan
      POSTGRES_DB: trackplan
      POSTGRES_PASSWORD: ${TRACKPLAN_POSTGRES_PASSWORD:-trackplan}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    networks: [pg]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "trackplan", "-d", "trackplan", "-h", "127.0.0.1"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 10s
    restart: unless-stopped
    stop_grace_period: 60s

  # Two replicas, each with its own worker pool, no volume: the store is PostgreSQL. On the
  # profile's network they answer to "replica" too, the name deploy/nginx.conf balances over.
  pg-replica:
    <<: *trackplan
    profiles: ["postgres"]
    environment:
      <<: *trackplan-env
      TRACKPLAN_DB: postgresql://trackplan:${TRACKPLAN_POSTGRES_PASSWORD:-trackplan}@postgres:5432/trackplan
    volumes: []
    networks:
      pg:
        aliases: [replica]
    depends_on:
      postgres:
        condition: service_healthy
    deploy:
      replicas: 2

  pg-nginx:
    image: nginx:1.27-alpine
    profiles: ["postgres"]
    depends_on:
      pg-replica:
        condition: service_healthy
    ports:
      - "127.0.0.1:8081:8080"
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    networks: [pg]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/livez"]
      interval: 15s
      timeout: 3s
      retries: 3

networks:
  # The postgres profile's own network: "replica" there names the pg-replica containers only.
  pg: {}

volumes:
  trackplan-data: {}
  postgres-data: {}
