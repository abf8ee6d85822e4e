"""Phone capture: the gravity samples recorded with a video, kept until the video arrives.

The capture page sends the samples first (``store_pending``: checked, written under
``<media root>/capture/<token>.json``) and then the video with the token; the upload moves the
samples beside the stored video as its sidecar (``attach``, ``device.sidecar_path``) before the
analysis job is queued, so the worker always finds them (method ``device``).
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import time
from pathlib import Path
from typing import Any

from app.config import Settings

MAX_SAMPLES = 40_000  # 60 Hz for 10 minutes; BBT takes one
MAX_BYTES = 4_000_000
SOURCES = ("devicemotion", "gravitysensor")
TOKEN = re.compile(r"^[A-Za-z0-9_-]{16,64}$")
# samples whose video never came (a closed tab, a failed upload) are swept after this; a slow
# upload of a long video takes minutes, not hours
PENDING_TTL_S = 6 * 3600


class CaptureError(ValueError):
    """Gravity samples refused, with the reason for the page."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def _pending_dir(settings: Settings) -> Path:
    return settings.media_root / "capture"


def parse_samples(raw: bytes) -> dict[str, Any]:
    """Check the page's JSON: {"source", "samples": [[t_ms, ax, ay, az, angle], ...], ...}.

    Returns:
        The cleaned document (source, samples as finite floats, orientation type, user agent).

    Raises:
        CaptureError: not that shape.
    """
    if len(raw) > MAX_BYTES:
        raise CaptureError("Too many gravity samples.")
    try:
        doc = json.loads(raw)
    except ValueError:
        raise CaptureError("The gravity samples are not JSON.") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("samples"), list):
        raise CaptureError("The gravity samples are missing.")
    rows = doc["samples"]
    if len(rows) > MAX_SAMPLES:
        raise CaptureError("Too many gravity samples.")
    samples = []
    for row in rows:
        if not (isinstance(row, list) and len(row) == 5):
            raise CaptureError("Each gravity sample is [t_ms, x, y, z, orientation].")
        values = [float(v) if isinstance(v, int | float) else math.nan for v in row]
        if all(math.isfinite(v) for v in values):
            samples.append(values)
    source = doc.get("source") if doc.get("source") in SOURCES else "devicemotion"
    return {
        "source": source,
        "samples": samples,
        "orientation": str(doc.get("orientation") or "")[:40],
        "user_agent": str(doc.get("user_agent") or "")[:300],
    }


def store_pending(raw: bytes, *, settings: Settings) -> str:
    """Check and keep the samples until their video arrives; returns the token naming them."""
    doc = parse_samples(raw)
    folder = _pending_dir(settings)
    folder.mkdir(parents=True, exist_ok=True)
    prune_pending(settings=settings)
    token = secrets.token_urlsafe(18)
    tmp = folder / f"{token}.part"
    tmp.write_text(json.dumps(doc), encoding="utf-8")
    os.replace(tmp, folder / f"{token}.json")
    return token


def prune_pending(*, settings: Settings, max_age_s: float = PENDING_TTL_S) -> int:
    """Delete pending samples (and half-written ones) older than ``max_age_s``; how many."""
    cutoff = time.time() - max_age_s
    gone = 0
    for path in _pending_dir(settings).glob("*.*"):
        if path.suffix in (".json", ".part") and path.stat().st_mtime < cutoff:
            path.unlink(missing_ok=True)
            gone += 1
    return gone


def check_token(token: str) -> None:
    """Raises CaptureError when ``token`` is given but is not one ``store_pending`` makes."""
    if token and not TOKEN.match(token):
        raise CaptureError("The gravity samples' token is not valid.")


def attach(token: str, video: Path, *, settings: Settings) -> bool:
    """Move the samples named ``token`` beside ``video`` as its sidecar; False when none.

    Raises:
        CaptureError: a malformed token.
    """
    from worker.pipeline.calibration.device import sidecar_path

    if not token:
        return False
    check_token(token)
    pending = _pending_dir(settings) / f"{token}.json"
    if not pending.is_file():
        return False
    os.replace(pending, sidecar_path(video))
    return True
