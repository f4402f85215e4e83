# The full agdrp stack on one machine:
#
#   docker compose -f deploy/compose.yaml up --build            # agdrp + PostgreSQL + Prometheus + Grafana
#   docker compose -f deploy/compose.yaml --profile loadgen up  # ... and a load generator driving it
#
# gRPC localhost:50051, HTTP (dashboard, /api/v1, /metrics) http://localhost:8080,
# Prometheus http://localhost:9090, Grafana http://localhost:3000 (dashboard "agdrp").
# Secrets come from the environment (or deploy/.env) with development defaults; see docs/DEPLOY.md.
name: agdrp

x-agdrp-image: &agdrp-image
  image: ${AGDRP_IMAGE:-agdrp:local}
  build:
    context: ..
    dockerfile: deploy/Dockerfile

x-database-url: &database-url
  DATABASE_URL: "postgres://${POSTGRES_USER:-agdrp}:${POSTGRES_PASSWORD:-agdrp-dev-only}\
    @postgres:5432/${POSTGRES_DB:-agdrp}"

services:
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

  # One-shot: brings the schema up to date, then exits 0 (agdrp waits for it).
  migrate:
    <<: *agdrp-image
    entrypoint: ["agdrp", "migrate"]
    environment:
      <<: *database-url
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  agdrp:
    <<: *agdrp-image
    environment:
      <<: *database-url
      # No default: unset or empty, the admin API is off (every admin call is refused). To swap
      # policies, put a token of at least 32 bytes in deploy/.env or the environment:
      #   echo "AGDRP_ADMIN_TOKEN=$(openssl rand -hex 32)" >> deploy/.env
      AGDRP_ADMIN_TOKEN: ${AGDRP_ADMIN_TOKEN:-}
      AGDRP_SCENARIO: ${AGDRP_SCENARIO:-/opt/agdrp/scenarios/paper.toml}
      AGDRP_GRPC: 0.0.0.0:50051
      AGDRP_HTTP: 0.0.0.0:8080
      AGDRP_ROUTER: ${AGDRP_ROUTER:-aoi-aware}
      AGDRP_SCHEDULER: ${AGDRP_SCHEDULER:-round-robin}
      AGDRP_SHUTDOWN_GRACE_S: "10"
      AGDRP_LOG: ${AGDRP_LOG:-info}
    ports:
      - "50051:50051"
      - "8080:8080"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "agdrp-healthcheck", "/readyz"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    # Longer than the drain: gRPC grace 10 s + HTTP grace 10 s + flushing the write queue.
    stop_grace_period: 40s
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v2.53.4
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --storage.tsdb.retention.time=15d
      - --web.enable-lifecycle
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
      - promdata:/prometheus
    ports:
      - "9090:9090"
    depends_on:
      - agdrp
    restart: unless-stopped

  grafana:
    image: grafana/grafana-oss:11.3.0
    environment:
      GF_SECURITY_ADMIN_USER: ${GRAFANA_ADMIN_USER:-admin}
      GF_SECURITY_ADMIN_PASSWORD: ${GRAFANA_ADMIN_PASSWORD:-agdrp-dev-only}
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/agdrp.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/agdrp.json:/var/lib/grafana/dashboards/agdrp.json:ro
      - grafanadata:/var/lib/grafana
    ports:
      - "3000:3000"
    depends_on:
      - prometheus
    restart: unless-stopped

  # Optional (profile "loadgen"): simulated vehicles attach, report and ask for next hops.
  loadgen:
    <<: *agdrp-image
    profiles: ["loadgen"]
    entrypoint: ["agdrp", "loadgen"]
    command:
      - --target
      - http://agdrp:50051
      - --scenario
      - /opt/agdrp/scenarios/paper.toml
      - --vehicles
      - ${LOADGEN_VEHICLES:-40}
      - --duration
      - ${LOADGEN_DURATION:-10m}
    depends_on:
      agdrp:
        condition: service_healthy
    restart: "no"

volumes:
  pgdata:
  promdata:
  grafanadata:
