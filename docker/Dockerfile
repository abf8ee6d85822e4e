# The CPU image used by docker-compose.yml for both `web` and `worker`.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN BBT_VENV=/opt/venv bash scripts/install.sh && ln -s /opt/venv/bin/bbt /usr/local/bin/bbt \
    && ln -s /opt/venv/bin/celery /usr/local/bin/celery
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1
EXPOSE 8000
CMD ["bbt", "serve", "--host", "0.0.0.0", "--no-worker"]
