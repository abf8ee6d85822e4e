"""The Celery app, configured from the settings.

Queues are explicit (``default`` for CPU work, ``gpu`` for heavy model backends, ``rescore``
for re-scoring fan-outs, so uploads never wait behind them) and ``task_create_missing_queues``
is off, so a typo'd queue is an error, not a silent new queue. ``acks_late`` +
``task_reject_on_worker_lost`` + idempotent tasks: a worker killed mid-job leaves the message
unacknowledged and the job runs again, from the start, elsewhere.

Heartbeats: every worker writes a file heartbeat (for ``alive_workers`` on the embedded broker)
and runs the hooks registered with ``on_heartbeat`` on each beat; ``worker/tasks.py`` renews the
leases of the recordings it is running there, which is how the page tells a lost worker within
``worker_lost_after_s`` (see ``app/services/jobs.py``).

Pool: workers run with ``--pool threads --concurrency 1`` (``bbt serve`` and docker-compose do):
one job at a time per worker, since one job's pose stage already keeps two cores busy (a decode
thread, and MediaPipe Pose and Hands in parallel threads). Scale with more worker processes.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from celery import Celery, signals
from kombu import Exchange, Queue
from kombu import pools as kombu_pools

from app.config import Settings, get_settings

log = logging.getLogger(__name__)
HEARTBEAT_S = 5.0
QUEUES = ("default", "gpu", "rescore")  # before the settings' queue prefix


def configure(app: Celery, settings: Settings | None = None) -> Celery:
    """(Re)apply the settings to ``app``; tests call it after changing the environment."""
    s = settings or get_settings()
    exchange = Exchange(s.queue("bbt"), type="direct")
    transport = dict(s.broker_transport_options)
    if s.celery_broker_url.startswith(("redis://", "rediss://")):
        transport.setdefault("socket_connect_timeout", 5)  # an unreachable broker fails fast
    app.conf.update(
        broker_url=s.celery_broker_url,
        result_backend=s.celery_result_backend,
        task_queues=tuple(Queue(s.queue(name), exchange, routing_key=name) for name in QUEUES),
        task_default_queue=s.queue("default"),
        task_default_exchange=s.queue("bbt"),
        task_default_routing_key="default",
        task_create_missing_queues=False,
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        task_track_started=True,
        task_ignore_result=True,  # nothing reads task results; job state lives in the rows
        worker_prefetch_multiplier=1,
        worker_hijack_root_logger=False,
        broker_transport_options=transport,
        broker_connection_retry_on_startup=True,
        result_expires=24 * 3600,
        task_serializer="json",
        accept_content=["json"],
        timezone="UTC",
        imports=("worker.tasks",),
    )
    # forget broker connections opened with the previous settings (a test's own Redis)
    if app._pool is not None:
        app._pool.force_close_all()
        app._pool = None
    if "amqp" in app.__dict__:
        app.amqp._producer_pool = None
    # kombu keeps producer pools in a process-wide registry keyed by the broker's address: a
    # pool over the connections just closed would be handed out again ("Acquire on closed pool")
    kombu_pools.reset()
    return app


celery_app = configure(Celery("bbt"))


_hooks: list[Callable[[], None]] = []


def on_heartbeat(hook: Callable[[], None]) -> Callable[[], None]:
    """Run ``hook`` on every heartbeat of a worker process (errors are logged, not raised)."""
    _hooks.append(hook)
    return hook


def _beat(path: Any, hostname: str) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"hostname": hostname, "pid": os.getpid(), "at": time.time()}))
    os.replace(tmp, path)
    for hook in _hooks:
        try:
            hook()
        except Exception as exc:  # a database outage must not stop the file heartbeat
            log.warning("heartbeat hook %s failed: %s", hook.__name__, type(exc).__name__)


def _heartbeat_loop(hostname: str, stop: threading.Event) -> None:
    s = get_settings()
    s.heartbeat_dir.mkdir(parents=True, exist_ok=True)
    path = s.heartbeat_dir / f"{hostname}.json"
    while not stop.is_set():
        try:
            _beat(path, hostname)
        except OSError as exc:
            log.warning("heartbeat file not written: %s", exc)
        stop.wait(HEARTBEAT_S)
    path.unlink(missing_ok=True)


_stop = threading.Event()


@signals.worker_init.connect
def _private_files(**_: Any) -> None:
    """Videos, analyses and var files the worker writes are 0600 (folders 0700); numba's
    compiled code (umap, the box fits) is cached in the configured var folder."""
    from app.security import restrict_file_modes

    settings = get_settings()
    restrict_file_modes(settings)
    os.environ.setdefault("NUMBA_CACHE_DIR", str(settings.var_dir / "numba-cache"))


@signals.worker_ready.connect
def _start_heartbeat(sender: Any = None, **_: Any) -> None:
    """File heartbeats, for brokers without remote control (the embedded filesystem one)."""
    name = getattr(sender, "hostname", None) or f"worker@{socket.gethostname()}-{os.getpid()}"
    threading.Thread(target=_heartbeat_loop, args=(name, _stop), daemon=True).start()


@signals.worker_ready.connect
def _preload_torch(**_: Any) -> None:
    """Import torch and compile the box fits' loops once, in the background, when the worker
    starts: the learned box mask (calibration/boxnet.py) would otherwise pay its ~1 s import,
    and the fits (calibration/kernels.py) their compile, inside the first calibration."""

    def load() -> None:
        try:
            import torch  # noqa: F401
        except ImportError:  # the box net then says so when used
            log.warning("torch is not importable; the learned box mask is unavailable")
        try:  # the box fits' compiled loops: seconds to compile once per machine
            from worker.pipeline.calibration.kernels import warm_up

            warm_up()
        except Exception:  # the fits compile on first use instead
            log.exception("could not warm up the calibration kernels")

    threading.Thread(target=load, name="preload-torch", daemon=True).start()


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
