"""The recording page's movement card: block count check, phase timeline, per-cycle table.

Reads the analysis folder's movement.json (``worker.pipeline.movement``) once per change and
shapes it for ``templates/_movement.html``; nothing here computes movement.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from app.models import Recording
from worker.pipeline.movement import MOVEMENT_JSON, PHASES, read_movement

COUNT_TOLERANCE = 2  # blocks: a larger difference from the therapist's count is flagged
TEST_S = 60.0  # the BBT counts blocks moved in 60 s
FULL_TEST_S = 55.0  # a shorter recording holds only part of the test: counts not comparable
_EDGES = ("start_s", "grasp_start_s", "grasp_end_s", "release_start_s", "release_end_s",
          "end_s")  # fmt: skip


@lru_cache(maxsize=64)
def _read(folder: str, _mtime: float) -> dict[str, Any] | None:
    try:
        return read_movement(folder)
    except (OSError, ValueError):
        return None


def read_cached(folder: Path | None) -> dict[str, Any] | None:
    """The analysis folder's movement.json (read once per change), or None without one.
    Shared between callers: do not modify."""
    if folder is None:
        return None
    try:
        mtime = (folder / MOVEMENT_JSON).stat().st_mtime
    except OSError:
        return None
    return _read(str(folder), mtime)


def _nearest_overlay(time_s: float, overlays: list[str], fps: float) -> str | None:
    """The overlay file (``frame_00042.png``) nearest in time, or None."""
    best, gap = None, float("inf")
    for name in overlays:
        try:
            frame = int(Path(name).stem.split("_")[-1])
        except ValueError:
            continue
        if abs(frame / fps - time_s) < gap:
            best, gap = Path(name).name, abs(frame / fps - time_s)
    return best


def _timeline(cycles: list[dict[str, Any]], duration: float, overlays: list[str], fps: float,
              rec_id: int) -> list[dict[str, Any]]:  # fmt: skip
    """Flex segments in time order: gaps and each cycle's five phases, widths in % of the
    recording; a cycle's phases link to the overlay nearest the cycle's middle."""
    out: list[dict[str, Any]] = []
    at = 0.0
    for c in cycles:
        start, end = max(c["start_s"], at), min(c["end_s"], duration)
        if end <= start:
            continue
        if start > at:
            out.append({"kind": "gap", "width": 100 * (start - at) / duration})
        name = _nearest_overlay(0.5 * (start + end), overlays, fps)
        href = f"/recordings/{rec_id}/overlays/{name}" if name else None
        for j, phase in enumerate(PHASES):
            a, b = max(c[_EDGES[j]], start), min(c[_EDGES[j + 1]], end)
            if b > a:
                note = "" if c["completed"] else " (no block carried across)"
                title = f"cycle {c['index'] + 1}: {phase} {a:.2f}-{b:.2f} s{note}"
                out.append({"kind": phase, "width": 100 * (b - a) / duration, "href": href,
                            "title": title})  # fmt: skip
        at = end
    if at < duration:
        out.append({"kind": "gap", "width": 100 * (duration - at) / duration})
    return out


def movement_view(
    folder: Path | None, *, recording: Recording, summary: dict[str, Any] | None
) -> dict[str, Any] | None:
    """What ``_movement.html`` shows, or None when the folder has no movement.json."""
    if folder is None or summary is None:
        return None
    data = read_cached(folder)
    if data is None:
        return None
    fps = float((summary.get("frames") or {}).get("fps") or 22.0)
    duration = float((summary.get("media") or {}).get("duration_s") or 0.0)
    cycles = data.get("cycles") or []
    if cycles:
        duration = max(duration, float(cycles[-1]["end_s"]))
    therapist = recording.block_count
    video = int(data.get("transports") or 0)
    media_s = float((summary.get("media") or {}).get("duration_s") or duration)
    partial = media_s < FULL_TEST_S
    differs = not partial and therapist is not None and abs(video - therapist) > COUNT_TOLERANCE
    overlays = list(summary.get("overlays") or [])
    return {
        "data": data,
        "transports": video,
        "therapist": therapist,
        "difference": None if therapist is None else video - therapist,
        "differs": differs,
        "partial_s": round(media_s, 1) if partial and therapist is not None else None,
        "test_s": TEST_S,
        "tolerance": COUNT_TOLERANCE,
        "timeline": _timeline(cycles, duration, overlays, fps, recording.id) if duration else [],
        "cycles": cycles,
        "phases": PHASES,
    }
