"""The Celery app, configured from the settings.

Queues are explicit (``default`` for CPU work, ``gpu`` for heavy model backends) and
``task_create_missing_queues`` is off, so a typo'd queue is an error, not a silent new queue.
``acks_late`` + ``task_reject_on_worker_lost`` + idempotent tasks: a worker killed mid-job
leaves the message unacknowledged and the job runs again, from the start, elsewhere.

Pool: workers run with ``--pool threads --concurrency 1`` (``bbt serve`` and docker-compose do):
one job at a time per worker, since one job's pose stage already keeps two cores busy (a decode
thread, and MediaPipe Pose and Hands in parallel threads). Scale with more worker processes.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from typing import Any

from celery import Celery, signals
from kombu import Exchange, Queue

from app.config import Settings, get_settings

HEARTBEAT_S = 5.0


def configure(app: Celery, settings: Settings | None = None) -> Celery:
    """(Re)apply the settings to ``app``; tests call it after changing the environment."""
    s = settings or get_settings()
    exchange = Exchange(s.queue("bbt"), type="direct")
    app.conf.update(
        broker_url=s.celery_broker_url,
        result_backend=s.celery_result_backend,
        task_queues=(
            Queue(s.queue("default"), exchange, routing_key="default"),
            Queue(s.queue("gpu"), exchange, routing_key="gpu"),
        ),
        task_default_queue=s.queue("default"),
        task_default_exchange=s.queue("bbt"),
        task_default_routing_key="default",
        task_create_missing_queues=False,
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        task_track_started=True,
        worker_prefetch_multiplier=1,
        worker_hijack_root_logger=False,
        broker_transport_options=s.broker_transport_options,
        broker_connection_retry_on_startup=True,
        result_expires=24 * 3600,
        task_serializer="json",
        accept_content=["json"],
        timezone="UTC",
        imports=("worker.tasks",),
    )
    return app


celery_app = configure(Celery("bbt"))


def _heartbeat_loop(hostname: str, stop: threading.Event) -> None:
    s = get_settings()
    s.heartbeat_dir.mkdir(parents=True, exist_ok=True)
    path = s.heartbeat_dir / f"{hostname}.json"
    while not stop.is_set():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"hostname": hostname, "pid": os.getpid(), "at": time.time()}))
        os.replace(tmp, path)
        stop.wait(HEARTBEAT_S)
    path.unlink(missing_ok=True)


_stop = threading.Event()


@signals.worker_ready.connect
def _start_heartbeat(sender: Any = None, **_: Any) -> None:
    """File heartbeats, for brokers without remote control (the embedded filesystem one)."""
    name = getattr(sender, "hostname", None) or f"worker@{socket.gethostname()}-{os.getpid()}"
    threading.Thread(target=_heartbeat_loop, args=(name, _stop), daemon=True).start()


@signals.worker_shutdown.connect
def _stop_heartbeat(**_: Any) -> None:
    _stop.set()


def alive_workers(timeout_s: float = 1.0) -> list[str]:
    """Names of workers that answered recently (control ping, or a fresh heartbeat file)."""
    s = get_settings()
    if not s.embedded_broker:
        replies = celery_app.control.inspect(timeout=timeout_s).ping() or {}
        return sorted(replies)
    now = time.time()
    names = []
    for f in s.heartbeat_dir.glob("*.json"):
        try:
            data = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if now - float(data.get("at", 0)) < 3 * HEARTBEAT_S:
            names.append(str(data.get("hostname")))
    return sorted(names)
