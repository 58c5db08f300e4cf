# One master and N workers on one box.
#
#   echo "$(head -c 24 /dev/urandom | base64)" > deploy/token    # the shared secret
#   docker-compose -f deploy/docker-compose.yml up -d --scale worker=2
#   grpcurl -plaintext localhost:50051 list
#   open http://localhost:8080/                                  # the live page (read-only)
#
# The master's SQLite file lives in the named volume mbh-data. Works with
# docker-compose v1 and `docker compose` v2 (scale with --scale).
version: "3.7"

services:
  master:
    image: ${MBH_IMAGE:-mbhyperneat:latest}
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
      - master
      - serve
      - --listen
      - 0.0.0.0:50051
      - --db
      - /data/mbh.sqlite
      - --token-file
      - /run/secrets/mbh_token
      - --live
      - 0.0.0.0:8080
    ports:
      - "${MBH_PORT:-50051}:50051"
      # The live page, on the host's loopback only: it needs no token.
      - "127.0.0.1:${MBH_LIVE_PORT:-8080}:8080"
    volumes:
      - mbh-data:/data
    secrets:
      - mbh_token
    stop_signal: SIGTERM
    stop_grace_period: 45s
    healthcheck:
      test: ["CMD", "/usr/local/bin/master", "health", "--addr", "http://127.0.0.1:50051"]
      interval: 5s
      timeout: 3s
      retries: 5

  worker:
    image: ${MBH_IMAGE:-mbhyperneat:latest}
    command:
      - worker
      - connect
      - http://master:50051
      - --slots
      - "${MBH_SLOTS:-1}"
      - --token-file
      - /run/secrets/mbh_token
    secrets:
      - mbh_token
    depends_on:
      - master
    stop_signal: SIGTERM
    stop_grace_period: 60s

volumes:
  mbh-data:

secrets:
  mbh_token:
    file: ${MBH_TOKEN_FILE:-./token}
