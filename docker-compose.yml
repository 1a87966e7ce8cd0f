# The service on PostgreSQL: one API, N workers, one database.
#
#   docker compose up --build                      # API on http://127.0.0.1:8000, replay page on :8080, 2 workers
#   docker compose up --build --scale worker=4     # more workers; they share the queue safely
#
# Point it at an LLM by exporting T3_LLM_BASE_URL, T3_LLM_MODEL (and T3_LLM_API_KEY) before `up`;
# without one, plans run on the LLM-free solver backend. `migrate` runs once before the others start.
# The PostgreSQL password below is for this local stack only; change it for anything reachable.

x-t3-environment: &t3-environment
  DATABASE_URL: postgresql+psycopg://t3:t3-local-only@postgres:5432/t3
  T3_LLM_BASE_URL: ${T3_LLM_BASE_URL:-}
  T3_LLM_MODEL: ${T3_LLM_MODEL:-}
  T3_LLM_API_KEY: ${T3_LLM_API_KEY:-}
  T3_REQUIRE_API_KEYS: ${T3_REQUIRE_API_KEYS:-false}
  # bubblewrap around LLM-written controllers: auto uses it where the container allows user namespaces
  T3_SANDBOX_BUBBLEWRAP: ${T3_SANDBOX_BUBBLEWRAP:-auto}

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: t3
      POSTGRES_PASSWORD: t3-local-only
      POSTGRES_DB: t3
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U t3 -d t3"]
      interval: 2s
      timeout: 3s
      retries: 30

  migrate:
    build: .
    command: ["t3", "migrate"]
    environment: *t3-environment
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    build: .
    command: ["t3", "serve", "--host", "0.0.0.0", "--port", "8000", "--viewer-port", "8080", "--workers", "0", "--no-migrate"]
    environment:
      <<: *t3-environment
      T3_VIEWER_URL: http://127.0.0.1:8080/  # as the browser on this machine reaches the published port
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped

  worker:
    build: .
    command: ["t3", "worker"]
    environment: *t3-environment
    depends_on:
      migrate:
        condition: service_completed_successfully
    deploy:
      replicas: 2
    # SIGTERM: the worker stops claiming and finishes or releases its plans within T3_GRACE_SECONDS (30).
    stop_grace_period: 40s
    restart: unless-stopped

volumes:
  postgres-data:
