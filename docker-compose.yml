# The clinic / scale stack (DESIGN §5): PostgreSQL, Redis, the web app and N CPU workers.
#   BBT_SECRET_KEY=$(python -c 'import secrets; print(secrets.token_urlsafe(32))') docker compose up -d
#   docker compose run --rm web bbt create-user you@clinic.example --role admin
#   docker compose up -d --scale worker=3        # more CPU workers
# Same code as `bbt serve`; only the BBT_* environment differs (see app/config.py).
x-bbt-env: &bbt-env
  BBT_ENVIRONMENT: production
  BBT_SECRET_KEY: ${BBT_SECRET_KEY:?set BBT_SECRET_KEY}
  BBT_DATABASE_URL: postgresql+psycopg://bbt:${POSTGRES_PASSWORD:-bbt}@postgres:5432/bbt
  BBT_BROKER_URL: redis://redis:6379/0
  BBT_VAR_DIR: /data/var
  BBT_MEDIA_DIR: /data/media          # shared by web and workers (or S3-compatible storage)
  BBT_MAX_UPLOAD_MB: "1024"
  BBT_COOKIE_SECURE: ${BBT_COOKIE_SECURE:-false}   # true behind HTTPS

x-bbt-image: &bbt-image
  build: { context: ., dockerfile: docker/Dockerfile }
  image: bbt-vision:latest

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: bbt
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-bbt}
      POSTGRES_DB: bbt
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U bbt -d bbt"]
      interval: 5s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 20

  web:
    <<: *bbt-image
    # migrates, creates the first admin (one-time password in `docker compose logs web`), serves
    command: ["bbt", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    environment: *bbt-env
    ports: ["8000:8000"]
    volumes: [media:/data]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 15s
      retries: 5

  worker:
    <<: *bbt-image
    # one job at a time: a job's pose stage already uses two cores (see worker/celery_app.py)
    command: ["celery", "-A", "worker.celery_app", "worker", "--pool", "threads",
              "--concurrency", "1", "-Q", "default", "--loglevel", "INFO"]
    environment: *bbt-env
    volumes: [media:/data]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }

  # GPU worker for the heavy model backends (SAM 3D Body ...): its own image/environment, weights
  # from a local path, consuming only the `gpu` queue. Uncomment on a machine with an NVIDIA GPU.
  # gpu-worker:
  #   build: { context: ., dockerfile: docker/Dockerfile.gpu }
  #   command: ["celery", "-A", "worker.celery_app", "worker", "--pool", "threads",
  #             "--concurrency", "1", "-Q", "gpu", "--loglevel", "INFO"]
  #   environment:
  #     <<: *bbt-env
  #     BBT_POSE_BACKEND: sam3d_body
  #   volumes: [media:/data, /srv/models:/models:ro]
  #   deploy:
  #     resources:
  #       reservations:
  #         devices: [{ driver: nvidia, count: 1, capabilities: [gpu] }]
  #   depends_on: [postgres, redis]

volumes:
  pgdata:
  redisdata:
  media:
