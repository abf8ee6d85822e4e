"""``bbt serve [--host H] [--port P] [--no-worker] [--https]``: migrate, first admin, worker +
uvicorn.

``--https`` serves TLS with a self-signed certificate made once in ``<var dir>/tls/`` (with the
``cryptography`` package when installed, else the ``openssl`` command) and prints its SHA-256
fingerprint, so that a phone on the clinic network can open the capture page (browsers give the
camera and motion sensors to HTTPS pages only): the phone shows the fingerprint when it warns
about the certificate, and the therapist checks it against the one printed here. In production
put a reverse proxy with a real certificate in front instead (README).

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
from pathlib import Path
from types import FrameType
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the web app (and one worker) on this machine")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--no-worker", action="store_true", help="do not start a worker process")
    p.add_argument("--concurrency", type=int, default=1, help="jobs the worker runs at once")
    p.add_argument("--demo", action="store_true", help="serve the demo clinic of `bbt demo`")
    p.add_argument("--https", action="store_true",
                   help="serve HTTPS, self-signed (for phones on the clinic network)")  # fmt: skip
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


def _lan_address() -> str | None:
    """This machine's address on its default route (no packet is sent), or None."""
    import socket

    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("192.0.2.1", 9))  # TEST-NET-1: only picks the outgoing interface
        return str(s.getsockname()[0])
    return None


def _names(host: str) -> tuple[list[str], list[str]]:
    """(DNS names, IP addresses) the certificate is for."""
    import ipaddress
    import socket

    dns, ips = ["localhost", socket.gethostname()], ["127.0.0.1"]
    for h in (host, _lan_address()):
        if not h or h in ("0.0.0.0", "::"):
            continue
        try:
            ipaddress.ip_address(h)
            ips.append(h)
        except ValueError:
            dns.append(h)
    return sorted(set(dns)), sorted(set(ips))


def _make_certificate(cert: Path, key: Path, host: str) -> None:
    dns, ips = _names(host)
    try:
        _make_with_cryptography(cert, key, dns, ips)
    except ImportError:
        san = ",".join([f"DNS:{d}" for d in dns] + [f"IP:{i}" for i in ips])
        subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "825",
                        "-subj", "/CN=BBT Vision (self-signed)", "-addext",
                        f"subjectAltName={san}", "-keyout", str(key), "-out", str(cert)],
                       check=True, capture_output=True)  # fmt: skip


def _make_with_cryptography(cert: Path, key: Path, dns: list[str], ips: list[str]) -> None:
    import datetime as dt
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import NameOID

    pk = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "BBT Vision (self-signed)")])
    now = dt.datetime.now(dt.UTC)
    alt = [x509.DNSName(d) for d in dns] + [x509.IPAddress(ipaddress.ip_address(i)) for i in ips]
    crt = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
           .public_key(pk.public_key()).serial_number(x509.random_serial_number())
           .not_valid_before(now).not_valid_after(now + dt.timedelta(days=825))
           .add_extension(x509.SubjectAlternativeName(alt), critical=False)
           .sign(pk, hashes.SHA256()))  # fmt: skip
    key.write_bytes(pk.private_bytes(serialization.Encoding.PEM,
                                     serialization.PrivateFormat.TraditionalOpenSSL,
                                     serialization.NoEncryption()))  # fmt: skip
    cert.write_bytes(crt.public_bytes(serialization.Encoding.PEM))


def fingerprint(cert: Path) -> str:
    """SHA-256 fingerprint of a PEM certificate, as browsers show it (AB:CD:...)."""
    import base64
    import hashlib

    body = "".join(
        line for line in cert.read_text().splitlines() if line and not line.startswith("-----")
    )
    digest = hashlib.sha256(base64.b64decode(body)).hexdigest().upper()
    return ":".join(digest[i : i + 2] for i in range(0, len(digest), 2))


def ensure_certificate(var_dir: Path, host: str = "0.0.0.0") -> tuple[Path, Path]:
    """The self-signed certificate and key in ``<var_dir>/tls`` (made on first use, key 0600)."""
    folder = var_dir / "tls"
    folder.mkdir(parents=True, exist_ok=True)
    cert, key = folder / "cert.pem", folder / "key.pem"
    if not (cert.is_file() and key.is_file()):
        old = os.umask(0o077)  # the key is never readable by others, not even for a moment
        try:
            _make_certificate(cert, key, host)
        finally:
            os.umask(old)
    key.chmod(0o600)
    return cert, key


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

    if getattr(args, "demo", False):  # before anything reads the settings
        from app.services.demo import use_demo_settings

        print(f"Serving the SYNTHETIC demo clinic from {use_demo_settings()}", flush=True)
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
        tls: dict[str, Any] = {}
        if getattr(args, "https", False):
            cert, key = ensure_certificate(get_settings().var_dir, args.host)
            tls = {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}
            print(f"HTTPS with the self-signed certificate {cert}", flush=True)
            print(f"  SHA-256 fingerprint {fingerprint(cert)}", flush=True)
        uvicorn.run(
            "app.main:create_app",
            factory=True,
            host=args.host,
            port=args.port,
            log_level="info",
            access_log=False,
            **tls,
        )
    except (KeyboardInterrupt, _Stop):
        pass
    finally:
        if worker is not None:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not orphan it
            stop_worker(worker)
    return 0
