"""``bbt serve [--host H] [--port P] [--no-worker]``: migrate, first admin, worker + uvicorn.

On the embedded default (no BBT_BROKER_URL) one Celery worker process is started beside the web
server with ``--pool threads --concurrency 1`` (one job keeps two cores busy). With a real
broker, run workers yourself (``celery -A worker.celery_app worker``)
or keep the one started here.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the web app (and one worker) on this machine")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--no-worker", action="store_true", help="do not start a worker process")
    p.add_argument("--concurrency", type=int, default=1, help="jobs the worker runs at once")
    p.set_defaults(func=run)


def worker_command(concurrency: int = 1) -> list[str]:
    from app.config import get_settings

    s = get_settings()
    queues = ",".join((s.queue("default"), s.queue("gpu")))
    return [
        sys.executable,
        "-m",
        "celery",
        "-A",
        "worker.celery_app",
        "worker",
        "--pool",
        "threads",
        "--concurrency",
        str(concurrency),
        "-Q",
        queues,
        "--loglevel",
        "INFO",
        "--without-gossip",
        "--without-mingle",
    ]


def bootstrap() -> None:
    """Folders, migrations, and an admin with a one-time password on the very first start."""
    from app import migrate
    from app.config import get_settings
    from app.db import session_scope
    from app.services.users import ensure_first_admin

    get_settings().ensure_dirs()
    migrate.upgrade()
    with session_scope() as session:
        password = ensure_first_admin(session)
        session.commit()
    if password:
        print("=" * 64, flush=True)
        print("First start: created admin@localhost", flush=True)
        print(
            f"one-time password: {password}   (shown once; add users at /admin/users)", flush=True
        )
        print("=" * 64, flush=True)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.config import get_settings

    bootstrap()
    worker = None
    if not args.no_worker and get_settings().start_worker:
        worker = subprocess.Popen(worker_command(args.concurrency), env=os.environ.copy())
    try:
        uvicorn.run(
            "app.main:create_app",
            factory=True,
            host=args.host,
            port=args.port,
            log_level="info",
            access_log=False,
        )
    finally:
        if worker is not None and worker.poll() is None:
            worker.send_signal(signal.SIGTERM)
            try:
                worker.wait(timeout=20)
            except subprocess.TimeoutExpired:
                worker.kill()
    return 0
