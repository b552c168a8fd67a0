# linesplat with Docker Compose (or podman-compose). docs/service.md, "Container image".
#
#   docker compose up -d                    one node on its embedded SQLite: http://127.0.0.1:8080/
#   docker compose --profile postgres up -d postgres node-a node-b
#                                           PostgreSQL 15 and two nodes sharing it and one blob
#                                           volume: http://127.0.0.1:8081/ and :8082/
#
# LINESPLAT_IMAGE names another image; LINESPLAT_PORT, LINESPLAT_PORT_A and LINESPLAT_PORT_B
# other host ports. Change the PostgreSQL password (POSTGRES_PASSWORD and the two database URLs)
# before exposing anything beyond this machine.
name: linesplat

x-linesplat: &linesplat
  image: ${LINESPLAT_IMAGE:-localhost/linesplat:latest}
  build: .
  restart: unless-stopped
  # `docker stop` waits 10 s before SIGKILL; the image's shutdown grace is 8 s.
  stop_grace_period: 10s
  healthcheck:
    test: ["CMD", "linesplat", "healthcheck"]
    interval: 30s
    timeout: 5s
    start_period: 10s
    retries: 3

services:
  linesplat:
    <<: *linesplat
    ports:
      - "127.0.0.1:${LINESPLAT_PORT:-8080}:8080"
    volumes:
      - data:/var/lib/linesplat/data

  postgres:
    profiles: ["postgres"]
    image: docker.io/library/postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: linesplat
      POSTGRES_PASSWORD: linesplat
      POSTGRES_DB: linesplat
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "linesplat", "-d", "linesplat"]
      interval: 5s
      timeout: 5s
      retries: 10

  node-a:
    <<: *linesplat
    profiles: ["postgres"]
    depends_on:
      postgres:
        condition: service_healthy
    environment: &node-env
      LINESPLAT_DATABASE_URL: postgres://linesplat:linesplat@postgres/linesplat
      # One blob store for both nodes: either serves the results of jobs the other ran.
      LINESPLAT_BLOB_URL: /var/lib/linesplat/blobs
    ports:
      - "127.0.0.1:${LINESPLAT_PORT_A:-8081}:8080"
    volumes:
      - blobs:/var/lib/linesplat/blobs

  node-b:
    <<: *linesplat
    profiles: ["postgres"]
    depends_on:
      postgres:
        condition: service_healthy
    environment: *node-env
    ports:
      - "127.0.0.1:${LINESPLAT_PORT_B:-8082}:8080"
    volumes:
      - blobs:/var/lib/linesplat/blobs

volumes:
  data:
  pgdata:
  blobs:
