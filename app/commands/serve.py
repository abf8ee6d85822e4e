"""``bbt serve [--host H] [--port P] [--no-worker]``: migrate, first admin, worker + uvicorn.

On the embedded default (no BBT_BROKER_URL) one Celery worker process is started beside the web
server with ``--pool threads --concurrency 1`` (one job keeps two cores busy), consuming every
queue (``default``, ``gpu``, ``rescore``). With a real broker, run workers yourself
(``celery -A worker.celery_app worker -Q default,rescore``) or keep the one started here.

SIGTERM (systemd, docker stop) and SIGINT stop the web server, then the worker (a warm
shutdown: its running job finishes or, after 20 s, is killed and runs again on the next start).
The worker also gets SIGTERM if this process dies without cleaning up (Linux).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import signal
import subprocess
import sys
from types import FrameType


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the web app (and one worker) on this machine")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--no-worker", action="store_true", help="do not start a worker process")
    p.add_argument("--concurrency", type=int, default=1, help="jobs the worker runs at once")
    p.set_defaults(func=run)


def worker_command(concurrency: int = 1) -> list[str]:
    from app.config import get_settings
    from worker.celery_app import QUEUES

    s = get_settings()
    queues = ",".join(s.queue(name) for name in QUEUES)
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
    """Private file modes, folders, migrations, and on the very first start an admin whose
    one-time password goes to a 0600 file in the var dir (never to the log)."""
    from app import migrate
    from app.config import get_settings
    from app.db import session_scope
    from app.security import first_admin_file, restrict_file_modes, write_private_file
    from app.services.users import FIRST_ADMIN_EMAIL, ensure_first_admin

    restrict_file_modes(get_settings())  # the database, media and the worker (a child) too
    get_settings().ensure_dirs()
    migrate.upgrade()
    with session_scope() as session:
        password = ensure_first_admin(session)
        if password:
            path = write_private_file(first_admin_file(get_settings()), password + "\n")
        session.commit()
    if password:
        print("=" * 64, flush=True)
        print(f"First start: created {FIRST_ADMIN_EMAIL}; its one-time password is in", flush=True)
        print(f"  {path.resolve()}", flush=True)
        print("(only this user can read it; it goes once the password is changed)", flush=True)
        print("=" * 64, flush=True)


class _Stop(BaseException):
    """SIGTERM arrived: unwind to ``run``'s cleanup and exit 0, like SIGINT."""


def _stop_on_signal(_signum: int, _frame: FrameType | None) -> None:
    raise _Stop()


def _die_with_parent() -> None:
    """In the worker child, before exec: SIGTERM when this process dies (Linux prctl)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_worker(worker: subprocess.Popen[bytes], timeout_s: float = 20) -> None:
    if worker.poll() is None:
        worker.send_signal(signal.SIGTERM)
        try:
            worker.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            worker.kill()
            worker.wait()


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.config import get_settings

    # uvicorn handles SIGTERM/SIGINT itself, then re-raises the signal once it has stopped; the
    # default SIGTERM action would end this process there, before the worker is stopped
    signal.signal(signal.SIGTERM, _stop_on_signal)
    worker = None
    try:
        bootstrap()
        if not args.no_worker and get_settings().start_worker:
            preexec = _die_with_parent if sys.platform.startswith("linux") else None
            worker = subprocess.Popen(
                worker_command(args.concurrency), env=os.environ.copy(), preexec_fn=preexec
            )
        uvicorn.run(
            "app.main:create_app",
            factory=True,
            host=args.host,
            port=args.port,
            log_level="info",
            access_log=False,
        )
    except (KeyboardInterrupt, _Stop):
        pass
    finally:
        if worker is not None:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not orphan it
            stop_worker(worker)
    return 0
