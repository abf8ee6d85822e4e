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
    # migrates, creates the first admin (one-time password in /data/var/first-admin-password:
    # `docker compose exec web cat /data/var/first-admin-password`), serves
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
    # one job at a time: a job's pose stage already uses two cores (see worker/celery_app.py).
    # `rescore` holds re-scoring fan-outs; a worker takes from its queues in turn, so an upload
    # waits behind at most one scoring job. Each worker also runs the sweeper (re-sends jobs
    # queued while Redis was down, or whose worker was lost): any number can be scaled up.
    command: ["celery", "-A", "worker.celery_app", "worker", "--pool", "threads",
              "--concurrency", "1", "-Q", "default,rescore", "--loglevel", "INFO"]
    stop_grace_period: 30s   # SIGTERM: the running job may finish (or it runs again elsewhere)
    environment: *bbt-env
    volumes: [media:/data]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }

  # GPU worker for the paper's models (README "GPU backends"): image docker/Dockerfile.gpu holds
  # the worker (+ SAM 3D Body on PYTHONPATH) and the SegMAN and SAM 3D Objects environments in
  # /opt/envs; weights are read from /srv/models (nothing is downloaded). Consumes only the `gpu`
  # queue; jobs go there when BBT_POSE_BACKEND=sam3d_body is also set for the web service.
  # Start: docker compose --profile gpu up -d gpu-worker
  # Check: docker compose --profile gpu run --rm gpu-worker bbt doctor --backend sam3d_body
  gpu-worker:
    profiles: [gpu]
    build: { context: ., dockerfile: docker/Dockerfile.gpu }
    image: bbt-vision-gpu:latest
    command: ["celery", "-A", "worker.celery_app", "worker", "--pool", "threads",
              "--concurrency", "1", "-Q", "gpu", "--loglevel", "INFO"]
    environment:
      <<: *bbt-env
      BBT_POSE_BACKEND: sam3d_body
      BBT_GPU_DEVICE: cuda               # the one GPU reserved below is the container's cuda:0
      PYTHONPATH: /opt/sam-3d-body       # upstream has no setup.py: the checkout is the package
      BBT_SAM3D_BODY_CHECKPOINT: /models/sam-3d-body-dinov3/model.ckpt
      BBT_SAM3D_BODY_MHR_PATH: /models/sam-3d-body-dinov3/assets/mhr_model.pt
      BBT_SAM3D_BODY_DETECTOR_PATH: /models/vitdet          # holds model_final_f05665.pkl
      BBT_SEGMAN_PYTHON: /opt/envs/segman/bin/python          # Python 3.10, torch 2.1.2
      BBT_SEGMAN_REPO: /opt/SegMAN
      BBT_SEGMAN_CONFIG: /models/segman/segman_bbt.py
      BBT_SEGMAN_CHECKPOINT: /models/segman/segman_bbt.pth
      BBT_SAM3D_OBJECTS_PYTHON: /opt/envs/sam3d-objects/bin/python  # Python 3.11, torch 2.5.1
      BBT_SAM3D_OBJECTS_REPO: /opt/sam-3d-objects
      BBT_SAM3D_OBJECTS_CONFIG: /models/sam-3d-objects/checkpoints/hf/pipeline.yaml
      HF_HOME: /models/hf-cache          # MoGe (Ruicheng/moge-vitl), downloaded beforehand
      TORCH_HOME: /models/torch-cache    # torch.hub weights, if pipeline.yaml names any
      HF_HUB_OFFLINE: "1"
    volumes: [media:/data, /srv/models:/models:ro]
    deploy:
      resources:
        reservations:
          devices: [{ driver: nvidia, device_ids: ["0"], capabilities: [gpu] }]
    depends_on:
      postgres: { condition: service_healthy }
      redis: { condition: service_healthy }

volumes:
  pgdata:
  redisdata:
  media:
