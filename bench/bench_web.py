"""Web benchmark: page latency with a seeded clinic, and web-process memory during a big upload.

    .venv/bin/python bench/bench_web.py [--patients 1000] [--per-patient 10] [--requests 300]
                                        [--concurrency 4] [--upload-mb 500] [--database-url URL]

Seeds ``patients × per-patient`` analysed, scored recordings (5 visits × both hands; their
artifacts cycle over a few synthetic analyses), starts the app under uvicorn in its own process
on loopback, logs in, and drives it with an asyncio httpx load generator: ``--concurrency``
clients in a closed loop. Reports median / p95 request time (client-side, loopback, so it is the
server's time plus ~0.2 ms) for the patient list, a patient report and a recording page, then
the web process's peak RSS (VmHWM) before and while ``--upload-mb`` MB are streamed in.
Default database: a fresh SQLite file (the embedded default); pass a PostgreSQL URL to use that.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import datetime as dt
import os
import random
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PASSWORD = "bench-password-1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def seed(n_patients: int, per_patient: int, var: Path) -> dict[str, int]:
    """Fill the database; returns counts. Runs in this process with the bench environment."""
    from sqlalchemy import insert, select

    from app import migrate
    from app.config import get_settings
    from app.db import session_scope
    from app.models import AngleSeries, Patient, Recording, Score, Visit
    from app.services.demo import add_synthetic_healthy, build_and_activate
    from app.services.reference_cache import load_reference
    from app.services.users import create_user
    from worker.pipeline import synth

    s = get_settings()
    s.ensure_dirs()
    migrate.upgrade()
    out = s.media_root / "bench"
    with session_scope() as session:
        create_user(session, email="bench@clinic.test", password=PASSWORD, role="therapist")
        session.commit()
        ids = add_synthetic_healthy(
            session, out_dir=out / "healthy", subjects=6, seed=1, duration_s=40.0
        )
        ref = build_and_activate(session, recording_ids=ids)
        session.commit()
        # a few real synthetic analyses, each scored once; the seeded rows cycle over them
        templates = []
        for k, cond in enumerate(list(synth.CONDITIONS)[:4]):
            m = synth.write_synthetic_set(
                out / f"t{k}", 2, cond, 0.5, 50 + k, duration_s=60.0, plot=False
            )
            with m.open(newline="") as fh:
                templates += [m.parent / r["folder"] for r in csv.DictReader(fh)]
        tmpl_rows = templates
        ref_id, version = ref.id, ref.version

    # score each template once through a throwaway recording to get its UMAP file
    from worker.pipeline import artifacts, scoring

    reference = load_reference(ref.artifact_path or "")
    tmpl: list[dict[str, object]] = []
    for folder in tmpl_rows:
        res = scoring.score_recording(artifacts.read_angles(folder), reference)
        import numpy as np

        np.savez_compressed(folder / f"umap-{version}.npz", umap=res.umap.astype("float32"))
        summ = artifacts.read_summary(folder)
        tmpl.append({"dir": str(folder.relative_to(s.media_root)), "score": res, "summary": summ})

    rng = random.Random(0)
    t0 = time.perf_counter()
    with session_scope() as session:
        conn = session.connection()
        visits_per = per_patient // 2
        base = dt.date(2025, 1, 1)
        conn.execute(
            insert(Patient),
            [
                {
                    "code": f"B{i:05d}",
                    "birth_year": 1940 + i % 50,
                    "affected_side": "right",
                    "diagnosis": rng.choice(["stroke", "TBI", "MS"]),
                    "synthetic": True,
                }
                for i in range(n_patients)
            ],
        )
        pids = list(session.scalars(select(Patient.id).order_by(Patient.id)))
        conn.execute(
            insert(Visit),
            [
                {"patient_id": p, "date": base + dt.timedelta(days=30 * k), "fma_ue": 30 + k}
                for p in pids
                for k in range(visits_per)
            ],
        )
        vids = list(session.scalars(select(Visit.id).order_by(Visit.id)))
        recs = []
        for j, v in enumerate(vids):
            for side, hand in (("MI", "right"), ("LI", "left")):
                t = tmpl[(j * 2 + len(recs)) % len(tmpl)]
                recs.append(
                    {
                        "visit_id": v,
                        "hand": hand,
                        "side": side,
                        "status": "done",
                        "progress": 1.0,
                        "block_count": rng.randint(10, 60),
                        "artifact_dir": t["dir"],
                        "synthetic": True,
                        "media": {
                            "container": "synthetic",
                            "codec": "-",
                            "width": 1920,
                            "height": 1080,
                            "fps": 22.0,
                            "duration_s": 60.0,
                        },
                    }
                )
        conn.execute(insert(Recording), recs)
        rows = session.execute(
            select(Recording.id, Recording.artifact_dir).where(Recording.visit_id.is_not(None))
        ).all()
        by_dir = {str(t["dir"]): t for t in tmpl}
        series, scores = [], []
        for rid, adir in rows:
            t = by_dir[adir]
            summ = t["summary"]
            res = t["score"]
            fr = summ["frames"]  # type: ignore[index]
            series.append({"recording_id": rid, "artifact_dir": adir, "frames_total": fr["total"],
                           "frames_valid": fr["valid"], "valid_fraction": fr["valid_fraction"],
                           "fps": fr["fps"], "backend": "synthetic", "warnings": {"items": []},
                           "stats": summ["angles"]})  # type: ignore[index]  # fmt: skip
            scores.append(
                {
                    "recording_id": rid,
                    "reference_set_id": ref_id,
                    "reference_version": version,
                    "scorable": True,
                    "ratio": res.score,
                    "distance_d": res.D,
                    "baseline_b": res.B,  # type: ignore[attr-defined]
                    "percentile": res.percentile,
                    "frames_used": res.frames_used,  # type: ignore[attr-defined]
                    "umap_path": f"{adir}/umap-{version}.npz",
                }
            )
        conn.execute(insert(AngleSeries), series)
        conn.execute(insert(Score), scores)
        session.commit()
    print(
        f"seeded {n_patients} patients, {len(rows)} recordings in {time.perf_counter() - t0:.1f} s"
    )
    return {"patients": n_patients, "recordings": len(rows), "max_pid": max(pids)}


async def _load(
    client: httpx.AsyncClient, urls: list[str], concurrency: int
) -> tuple[list[float], list[float], int]:
    """Closed-loop load; returns (server times from Server-Timing, client times, errors), ms."""
    queue = list(urls)
    times: list[float] = []
    server: list[float] = []
    errors = 0

    async def worker() -> None:
        nonlocal errors
        while queue:
            url = queue.pop()
            t = time.perf_counter()
            r = await client.get(url)
            times.append((time.perf_counter() - t) * 1000)
            timing = r.headers.get("server-timing", "")
            if "dur=" in timing:
                server.append(float(timing.split("dur=")[1]))
            if r.status_code != 200:
                errors += 1

    await asyncio.gather(*(worker() for _ in range(concurrency)))
    return server, times, errors


def _vmhwm(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _vmrss(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--patients", type=int, default=1000)
    ap.add_argument("--per-patient", type=int, default=10)
    ap.add_argument("--requests", type=int, default=300, help="requests per page kind")
    ap.add_argument("--concurrency", type=int, default=4)
    ap.add_argument("--upload-mb", type=int, default=500)
    ap.add_argument("--database-url", default="", help="default: SQLite in a temp folder")
    ap.add_argument("--keep", action="store_true", help="keep the temp folder")
    args = ap.parse_args()

    var = Path(tempfile.mkdtemp(prefix="bbt-webbench-"))
    env = {k: v for k, v in os.environ.items() if not k.startswith("BBT_")}
    env.update(
        {
            "BBT_VAR_DIR": str(var),
            "BBT_MAX_UPLOAD_MB": str(args.upload_mb + 10),
            "BBT_PASSWORD_TIME_COST": "1",
            "BBT_PASSWORD_MEMORY_KIB": "8192",
        }
    )
    if args.database_url:
        env["BBT_DATABASE_URL"] = args.database_url
    os.environ.update(env)
    counts = seed(args.patients, args.per_patient, var)

    port = _free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "app.main:create_app",
            "--factory",
            "--port",
            str(port),
            "--log-level",
            "warning",
            "--no-access-log",
        ],
        env=env,
        cwd=ROOT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                httpx.get(f"{base}/login", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        rows = asyncio.run(_run(base, args, counts, server.pid))
    finally:
        server.terminate()
        server.wait(20)
        if not args.keep:
            shutil.rmtree(var, ignore_errors=True)
    db = "PostgreSQL" if args.database_url.startswith("postgresql") else "SQLite (embedded)"
    print(
        f"\n{counts['patients']} patients × {args.per_patient} recordings, {db}, "
        f"{args.concurrency} concurrent clients, {args.requests} requests per page, loopback"
    )
    print(f"{'':<18}{'server time (Server-Timing)':>30}{'client time (loopback)':>26}")
    print(
        f"{'page':<18}{'median':>10}{'p95':>10}{'max':>10}{'median':>10}{'p95':>10}"
        f"{'errors':>8}   (ms)"
    )
    for name, server, times, errors in rows[0]:
        qs, qc = statistics.quantiles(server, n=20), statistics.quantiles(times, n=20)
        print(
            f"{name:<18}{statistics.median(server):>10.1f}{qs[18]:>10.1f}{max(server):>10.1f}"
            f"{statistics.median(times):>10.1f}{qc[18]:>10.1f}{errors:>8}"
        )
    print(rows[1])
    return 0


async def _run(base: str, args: argparse.Namespace, counts: dict[str, int], pid: int) -> Any:
    async with httpx.AsyncClient(base_url=base, timeout=120) as c:
        token = re.search(r'csrf-token" content="([^"]+)"', (await c.get("/login")).text)
        assert token
        r = await c.post(
            "/login",
            data={"email": "bench@clinic.test", "password": PASSWORD, "csrf_token": token.group(1)},
        )
        assert r.status_code == 303, r.text
        rng = random.Random(1)
        n_rec = counts["recordings"]
        kinds = {
            "patient list": [f"/patients?page={rng.randint(1, 20)}" for _ in range(args.requests)],
            "patient report": [
                f"/patients/{rng.randint(1, counts['patients'])}/report"
                for _ in range(args.requests)
            ],
            "visit comparison": [
                f"/patients/{rng.randint(1, counts['patients'])}/compare"
                for _ in range(args.requests)
            ],
            "recording page": [
                f"/recordings/{rng.randint(7, n_rec)}" for _ in range(args.requests)
            ],
        }
        out = []
        for name, urls in kinds.items():
            await _load(c, urls[:20], args.concurrency)  # warm caches and the connection pool
            server, times, errors = await _load(c, urls, args.concurrency)
            out.append((name, server, times, errors))
        # memory while a big upload streams in
        page = (await c.get("/patients/1")).text
        visit = re.search(r'href="/visits/(\d+)"', page)
        assert visit
        csrf = re.search(r'csrf-token" content="([^"]+)"', page)
        assert csrf
        before_rss, before_hwm = _vmrss(pid), _vmhwm(pid)
        chunk = os.urandom(1024 * 1024)

        async def body():  # type: ignore[no-untyped-def]
            for _ in range(args.upload_mb):
                yield chunk

        t = time.perf_counter()
        r = await c.post(
            f"/visits/{visit.group(1)}/recordings?hand=right&side=MI&filename=big.mp4",
            content=body(),
            headers={"X-CSRF-Token": csrf.group(1)},
        )
        secs = time.perf_counter() - t
        after_hwm = _vmhwm(pid)
        mem = (
            f"\nupload {args.upload_mb} MB streamed in {secs:.1f} s "
            f"({args.upload_mb / secs:.0f} MB/s; answer {r.status_code}: "
            f"{r.json().get('error', 'stored')[:60]})\n"
            f"web process RSS before {before_rss:.0f} MiB; peak RSS (VmHWM) before "
            f"{before_hwm:.0f} MiB, after {after_hwm:.0f} MiB (+{after_hwm - before_hwm:.0f} MiB)"
        )
        return out, mem


if __name__ == "__main__":
    sys.exit(main())
