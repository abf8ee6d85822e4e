"""Edge-fit restarts: whether the image's edges pin the box's pitch down, for low-confidence fits.

A box estimate whose edge support is low (a wooden box on a wooden table, a coarse learned mask)
may still be right: the support counts edge points, but what matters is whether the edges hold
the pose in one place. ``refine_with_edges`` is started again from poses a few degrees of pitch
off (``RESTART_OFFSETS_DEG``, around the silhouette fit it started from and around its result);
where every restart comes back to the same pitch, the fit sits in the one basin the edges allow;
where they settle elsewhere, the pitch was chance. Measured on the rendered tuning scenes
(``bench/bench_calibration_trust.py``, which can run all four), each costs an edge refinement,
so it runs only for estimates that fail on confidence alone and, as a check, for confident ones
(``automatic.needs_restarts``), and only the first two (``automatic.RESTART_COUNT``: the
silhouette start ±6° tell as much), skipping one that would start far from the estimate
(``RESTART_MAX_START_DEG``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from worker.pipeline.calibration.automatic import RESTART_COUNT, needs_restarts, restart_limit
from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.boxedges import EdgeFitParams, edge_costs, refine_with_edges
from worker.pipeline.calibration.boxfit import BoxFitParams

# (which pose, pitch offset in degrees): the silhouette start ±6° (the edge search's coarse
# basin) and its result ±4° (the fine one).
RESTART_OFFSETS_DEG = (("start", -6.0), ("start", 6.0), ("refined", -4.0), ("refined", 4.0))
# A restart that would start further than this from the estimate's pitch is not run: where the
# edges moved the pitch far from the silhouette fit's (a confident estimate may; a low-confidence
# one is decided only within automatic.RESTART_MAX_SHIFT_DEG = 3°, so its silhouette ±6° starts
# lie within 9°: unchanged), the start on the far side begins up to 15° away and often settles
# in another basin, which says nothing of the estimate's. Re-scored offline on tuning seeds 0-799
# (all four restarts of the 494 trusted on confidence, ``bench_calibration_trust.py --confident
# --restart-all``; no held-out seed): the confident check (CONFIDENT_RESTART_MAX_DEG) then
# refuses 26 fits within 3° instead of 43 (539 -> 556 of 800 trusted, p95 1.94 -> 1.98°, max
# 3.8° either way), the same 4 of the 6 over 3° and 8 of the 23 over 2° instead of 10 (the two
# let in 2.1° and 2.4° off, their far restart 12.8° and 14.9° out). 8°: 23 refused, 10°: 28, 12°:
# 31; the 3.3° fit of seed 424 is caught by a restart 7.9° out. Not kept: a limit that rises with
# the confidence (two of the four over 3° it catches have confidence 1.0, one 1.05° away); all
# four restarts, two of them to disagree (15 within 3° refused, but 3 of the 6 over 3° only);
# ignoring restarts that settle over 3° away (33 refused). Fresh held-out block 100840-100919,
# rule frozen, looked at once (all four restarts recorded, so both rules on the same runs): 57
# of 80 trusted (71 %), median 0.56°, p95 2.02°, max 3.39°, mIoU 0.978; the check without the
# skip 55 (69 %), p95 1.92°, max 3.39°; no check 60, max 4.17°. The two it keeps: 0.04° and
# 3.06° off (that one's far restart, 13.5° out, settled 1.5° away).
RESTART_MAX_START_DEG = 9.0


def pose_of(values: Sequence[float], size: tuple[int, int]) -> BoxPose:
    """A pose from its ``details`` list (pitch, roll, yaw, distance m, u, v px, focal px) and
    the image's (W, H)."""
    p = [float(v) for v in values]
    return BoxPose(p[0], p[1], p[2], p[3], p[4], p[5], p[6], size)


def restart_poses(start: BoxPose, refined: BoxPose) -> list[BoxPose]:
    """The poses the restarts begin from: ``RESTART_OFFSETS_DEG`` applied to the silhouette
    fit's pose (``start``) or the edge-refined one (``refined``)."""
    base = {"start": start, "refined": refined}
    return [replace(base[which], pitch_deg=base[which].pitch_deg + d)
            for which, d in RESTART_OFFSETS_DEG]  # fmt: skip


def near_starts(poses: list[BoxPose], pitch_deg: float, max_deg: float) -> list[BoxPose]:
    """The ``poses`` whose pitch lies within ``max_deg`` (degrees) of ``pitch_deg``, in order."""
    return [p for p in poses if abs(p.pitch_deg - pitch_deg) <= max_deg]


def restart_pitches(
    image: np.ndarray,
    box_mask: np.ndarray,
    start: BoxPose,
    refined: BoxPose,
    edges: EdgeFitParams,
    fit: BoxFitParams,
    weight: np.ndarray | None = None,
    stop_past_deg: float | None = None,
    count: int = len(RESTART_OFFSETS_DEG),
    max_start_deg: float | None = None,
) -> list[float]:
    """Pitches (degrees) the edge refinement settles at from each of ``restart_poses``.

    Args:
        image: (h, w, 3) uint8 RGB the refinement matched edges on (the frames' median).
        box_mask: (H, W) bool voted box mask; weight: (H, W) per-pixel trust, as for the fit.
        start, refined: the silhouette fit's pose and the edge-refined one (full size).
        edges, fit: the settings the refinement ran with.
        stop_past_deg: stop after the first restart that settles further than this from
            ``refined``'s pitch (the verdict is then known; each restart costs ~0.2 s at 1080p
            since the edge cost is compiled, ``kernels``; ~0.45 s before);
            None runs them all.
        count: run only the first ``count`` of ``restart_poses`` (``automatic.RESTART_COUNT``).
        max_start_deg: of those, skip the ones that start further than this from ``refined``'s
            pitch (``RESTART_MAX_START_DEG``); None runs them all.
    """
    pitches: list[float] = []
    poses = restart_poses(start, refined)[:count]
    if max_start_deg is not None:
        poses = near_starts(poses, refined.pitch_deg, max_start_deg)
    costs = edge_costs(image, box_mask, edges, fit, weight)  # the same for every restart
    for p in poses:
        got = refine_with_edges(image, box_mask, p, edges, fit, weight, costs).pose.pitch_deg
        pitches.append(round(float(got), 3))
        if stop_past_deg is not None and abs(pitches[-1] - refined.pitch_deg) > stop_past_deg:
            break
    return pitches


def restart_spread(pitch_deg: float, pitches: list[float]) -> float:
    """How far (degrees) the furthest restart settled from the estimate; inf with none."""
    return max((abs(p - pitch_deg) for p in pitches), default=float("inf"))


def silhouette_shift(details: dict[str, Any]) -> float:
    """How far (degrees) the edge refinement moved the pitch from the silhouette fit's."""
    return float(details["fit_pitch_deg"]) - float(details["silhouette_pitch_deg"])


def edge_restarts(
    source: Any,
    still: np.ndarray,
    box_mask: np.ndarray,
    weight: np.ndarray,
    details: dict[str, Any],
    size: tuple[int, int],
    confidence: float,
) -> tuple[float, list[float]] | None:
    """(spread degrees, pitches) of the edge fit restarted from poses a few degrees off
    (``restart_pitches``), for an estimate the restarts decide (``automatic.needs_restarts``:
    a low-confidence one they may rescue, a confident one they may refuse), as the box method
    runs them (those starting within ``RESTART_MAX_START_DEG`` of it), stopping past
    ``automatic.restart_limit``; None otherwise, or when the point-map ``source`` fits no edges
    (it costs one edge refinement per restart, ``automatic.RESTART_COUNT`` at most)."""
    edges = getattr(source, "edges", None)
    if edges is None or "silhouette_pose" not in details:
        return None
    if not needs_restarts(confidence, silhouette_shift(details)):
        return None
    start, refined = pose_of(details["silhouette_pose"], size), pose_of(details["box_pose"], size)
    pitches = restart_pitches(still, box_mask, start, refined, edges, source.params, weight,
                              restart_limit(confidence), RESTART_COUNT,
                              RESTART_MAX_START_DEG)  # fmt: skip
    return restart_spread(refined.pitch_deg, pitches), pitches
