# A city of 4 cells on one machine (docs/CLUSTER.md): NATS with JetStream, PostgreSQL shared by
# the cells (each writes and reconciles only its own rows), and cells 0-3 of the paper grid
# split 2x2.
#
#   docker compose -f deploy/compose.city.yaml up --build
#
# Cell i: gRPC localhost:5005i, HTTP (dashboard, /api/v1/cells, /metrics) http://localhost:808i.
name: agdrp-city

x-agdrp-image: &agdrp-image
  image: ${AGDRP_IMAGE:-agdrp:local}
  build:
    context: ..
    dockerfile: deploy/Dockerfile

x-database-url: &database-url
  DATABASE_URL: "postgres://${POSTGRES_USER:-agdrp}:${POSTGRES_PASSWORD:-agdrp-dev-only}\
    @postgres:5432/${POSTGRES_DB:-agdrp}"

x-cell-env: &cell-env
  <<: *database-url
  AGDRP_SCENARIO: ${AGDRP_SCENARIO:-/opt/agdrp/scenarios/paper.toml}
  AGDRP_CELLS: 2x2
  AGDRP_NATS: nats://nats:4222
  AGDRP_GRPC: 0.0.0.0:50051
  AGDRP_HTTP: 0.0.0.0:8080
  AGDRP_SHUTDOWN_GRACE_S: "10"
  AGDRP_LOG: ${AGDRP_LOG:-info}

x-cell: &cell
  <<: *agdrp-image
  depends_on:
    migrate:
      condition: service_completed_successfully
    nats:
      condition: service_started
  healthcheck:
    test: ["CMD", "agdrp-healthcheck", "/readyz"]
    interval: 10s
    timeout: 3s
    start_period: 20s
    retries: 3
  stop_grace_period: 40s
  restart: unless-stopped

services:
  nats:
    image: nats:2.10-alpine
    command: ["-js", "-sd", "/data", "-m", "8222"]
    volumes:
      - natsdata:/data
    restart: unless-stopped

  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-agdrp}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-agdrp-dev-only}
      POSTGRES_DB: ${POSTGRES_DB:-agdrp}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U \"$${POSTGRES_USER}\" -d \"$${POSTGRES_DB}\""]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  migrate:
    <<: *agdrp-image
    entrypoint: ["agdrp", "migrate"]
    environment:
      <<: *database-url
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  cell-0:
    <<: *cell
    environment:
      <<: *cell-env
      AGDRP_CELL: "0"
      AGDRP_ADVERTISE: cell-0:50051
    ports: ["50050:50051", "8080:8080"]

  cell-1:
    <<: *cell
    environment:
      <<: *cell-env
      AGDRP_CELL: "1"
      AGDRP_ADVERTISE: cell-1:50051
    ports: ["50051:50051", "8081:8080"]

  cell-2:
    <<: *cell
    environment:
      <<: *cell-env
      AGDRP_CELL: "2"
      AGDRP_ADVERTISE: cell-2:50051
    ports: ["50052:50051", "8082:8080"]

  cell-3:
    <<: *cell
    environment:
      <<: *cell-env
      AGDRP_CELL: "3"
      AGDRP_ADVERTISE: cell-3:50051
    ports: ["50053:50051", "8083:8080"]

volumes:
  pgdata:
  natsdata:
