"""Stage 4a, temporal filtering of the keypoints before the angles (issue 14).

MediaPipe's 2D hand keypoints are steady on a resting hand, its 3D depth is not: finger angles
computed frame by frame wander by several degrees. The whole recording is available, so the
filtering is offline and zero-phase, per tracked segment of each keypoint series:

1. **Hampel** outlier rejection (a sample further than ``hampel_sigmas`` robust SDs from its
   window's median is replaced by that median);
2. gaps of at most ``max_gap`` frames are bridged by linear interpolation (before 1) so the
   filter can run through them; longer gaps split the series (never filtered across a lost
   track), and every bridged frame is NaN again afterwards (never invented);
3. a zero-phase Butterworth low-pass (``cutoff_hz``, ``scipy.signal.filtfilt``) everywhere;
4. where the **2D** finger is static (its image keypoints, relative to the wrist, spread and
   drift less than a few percent of the palm over ``still_window`` frames,
   ``filtering_slow.still_frames``), its 3D keypoints get a much lower cutoff
   (``still_cutoff_hz``), run on that still stretch alone so no movement leaks in. The 2D
   evidence says nothing moved; what remains in 3D is depth noise. Before 1, frames where the
   3D finger sits in a second depth mode the image does not see are replaced by the dominant
   mode (``filtering_modes``, ``mode_check``);
5. elsewhere, where the 2D finger (or body, ``filter_body``) would lose nothing visible at a
   lower cutoff, its 3D gets that cutoff (``slow_gate``, ``filtering_slow``): 6 Hz keeps a
   0.2 s closure's peak speed but passes depth noise all along a slow movement.
6. last, each finger angle's holds are flattened by total-variation denoising, tied only
   across frames whose 2D finger shape does not move (``hold_tv``, ``filtering_tv``): a hold
   of 0.3 s between two 0.2 s closures is too short for 4 and 5, and 6 Hz leaves its depth
   noise, which a range reads as motion.

Before all that, a finger's first frames after its track (re)starts, while MediaPipe's 2D fit
still converges, take the finger's first settled shape where it is still once settled
(``filtering_checks.settling``); a frame's validity never changes for it. ``depth_doubts``
marks fingers whose 3D contradicts the 2D image (``filtering_checks``), and whole frames of a
wrong hand fit (``filtering_fit``; also left out of the filter): not scored. Settings:
``FilterParams`` (in summary.json and every reference).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from worker.pipeline import filtering_checks as checks
from worker.pipeline import filtering_slow as slow_mod
from worker.pipeline.filtering_checks import FINGER_JOINTS
from worker.pipeline.filtering_checks import noise_deg as noise_deg  # kinematics' name for it
from worker.pipeline.filtering_core import hampel as hampel
from worker.pipeline.filtering_core import interpolate as _interpolate
from worker.pipeline.filtering_core import lowpass as lowpass
from worker.pipeline.filtering_core import segments as segments
from worker.pipeline.filtering_fit import fit_doubts
from worker.pipeline.filtering_modes import close_holes, reject_modes, runs, still_lowpass
from worker.pipeline.filtering_tv import flatten_holds


@dataclass(frozen=True)
class FilterParams:
    """How keypoints are filtered before the angles; stored in summary.json and references.

    Attributes:
        method: "gated-butterworth" or "none" (raw per-frame angles).
        revision: the filter code's (1: before the mode check, bridged holes and the still
            stretches' edge handling; 2: before the track-start check; 3: before the hand-fit
            check; 4: before the depth check's 2D test; 5: before the slow gate; 6: before
            the angles' holds, ``hold_tv``), so frames from other code are never compared.
        cutoff_hz: Butterworth cutoff everywhere (keeps a 0.2 s finger closure's peak speed).
        order: Butterworth order (filtfilt doubles it, zero phase).
        still_cutoff_hz: cutoff on stretches where the 2D finger is static.
        still_window: frames over which 2D stillness is judged (odd).
        still_tolerance: 2D stillness: every joint's SD over the window (relative to the
            wrist) at most this fraction of the palm length (wrist to middle MCP, in the image).
        still_drift: ... and its drift across the window at most this fraction, or
            ``still_drift_px`` pixels where that is more (``filtering_slow.still_frames``).
        still_drift_px: see still_drift.
        still_bridge: holes of at most this many frames in a still stretch are closed: a real
            movement makes about ``still_window`` centred windows move, one 2D glitch only 1-2.
        hampel_window: frames in the outlier window (odd); hampel_sigmas: robust SDs allowed.
        max_gap: longest run of missing frames bridged inside a track, frames.
        depth_check: mark fingers whose 3D disagrees with the 2D (``depth_doubts``);
            depth_2d: see max_bone_change.
        max_bone_change: a bone whose 3D length differs from its recording median by more than
            this fraction is doubtful (with ``depth_2d``: where its 2D length did not change so).
        min_judged: a bone's direction is compared between 2D and 3D only where it is at least
            this many palm lengths long in both (shorter = pointing at the camera).
        mode_check: on still 2D stretches, replace frames whose 3D finger sits in a second
            depth mode the image does not see (``filtering_modes.reject_modes``), before 1.
        mode_sigmas, mode_floor, mode_ratio: its thresholds (3D distance in median 3D steps,
            and in palm lengths; the 2D/3D distance ratio under which the 2D did not move).
        settle_check: replace a finger's first frames after its track (re)starts while its 2D
            fit still converges (``filtering_checks.settling``) by its first settled shape,
            where the finger is still once settled; settle_tolerance (palm lengths),
            settle_frames (at most, per track), settle_window (frames after): its thresholds.
        fit_check: frames of a wrong whole-hand fit are doubtful and left out of the filter
            (``filtering_fit.fit_doubts``); fit_window, fit_tol, fit_jump, fit_still: its
            thresholds (frames; palm sizes; palm sizes; palm sizes per frame).
        slow_gate: step 5 (``filtering_slow``): frame by frame, the lowest of ``cutoff_hz``,
            ``slow_cutoff_hz``, ``slower_cutoff_hz`` (fingers; ``body_cutoff_hz``,
            ``body_slower_hz`` for the body; 0 = no such level) at which the 2D keypoints
            lose at most ``slow_rel`` of their movement over ``slow_window`` frames, or less
            than ``slow_jitter`` × their jitter (at least ``slow_floor`` palm lengths); and
            still stretches trimmed where their low-pass bends the 2D by more than that, or
            than ``still_trim`` × the jitter (fingers).
        hold_tv: step 6 (``filtering_tv.flatten_holds``): each finger angle total-variation
            denoised with λ = this many of its raw noise SDs (0 = off), tied only across frames
            whose 2D finger shape changes by at most ``hold_still`` palm lengths a frame (none
            at twice that; where the 2D jitter alone moves it more, nothing is tied), judged
            over ``hold_span`` frames each side; a plateau with a trend of more than
            ``hold_trend`` noise SDs is given back (a slow movement). Set back into the
            keypoints by turning each joint's distal chain: bone lengths and the wrist angle
            stay as filtered.
    """

    method: str = "gated-butterworth"
    revision: int = 7
    cutoff_hz: float = 6.0
    order: int = 4
    still_cutoff_hz: float = 0.5
    still_window: int = 9
    still_tolerance: float = 0.05
    still_drift: float = 0.02
    still_drift_px: float = 2.0
    still_bridge: int = 2
    hampel_window: int = 7
    hampel_sigmas: float = 3.0
    max_gap: int = 3
    depth_check: bool = True
    max_bone_change: float = 0.5
    depth_2d: bool = True
    min_judged: float = 0.3
    mode_check: bool = True
    mode_sigmas: float = 4.0
    mode_floor: float = 0.05
    mode_ratio: float = 0.25
    settle_check: bool = True
    settle_tolerance: float = 0.05
    settle_frames: int = 5
    settle_window: int = 9
    fit_check: bool = True
    fit_window: int = 45
    fit_tol: float = 0.15
    fit_jump: float = 0.15
    fit_still: float = 0.1
    slow_gate: bool = True
    slow_cutoff_hz: float = 2.0
    slower_cutoff_hz: float = 1.0
    slow_window: int = 9
    slow_rel: float = 0.05
    slow_jitter: float = 3.0
    slow_floor: float = 0.005
    still_trim: float = 20.0
    body_cutoff_hz: float = 3.0
    body_slower_hz: float = 1.5
    hold_tv: float = 1.25
    hold_still: float = 0.05
    hold_span: int = 2
    hold_trend: float = 2.0

    def __post_init__(self) -> None:
        if self.method not in ("gated-butterworth", "none"):
            raise ValueError(f"unknown filtering method {self.method!r}")
        if self.hampel_window % 2 == 0 or self.still_window % 2 == 0:
            raise ValueError("hampel_window and still_window must be odd")
        if not (0 < self.still_cutoff_hz <= self.cutoff_hz):
            raise ValueError("need 0 < still_cutoff_hz <= cutoff_hz")
        if self.slow_window % 2 == 0:
            raise ValueError("slow_window must be odd")
        if self.hold_tv < 0 or self.hold_span < 1:
            raise ValueError("need hold_tv >= 0 and hold_span >= 1")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


UNFILTERED = FilterParams(method="none", depth_check=False)


def settings_from(block: Mapping[str, Any]) -> FilterParams:
    """The FilterParams in a settings dict or a summary.json "filtering" block (other keys,
    such as "noise_deg", ignored)."""
    names = {f.name for f in fields(FilterParams)}
    # Settings stored before a revision were computed without its additions.
    old: dict[str, Any] = (
        {} if "revision" in block else {"revision": 1, "mode_check": False, "still_bridge": 0}
    )
    if block.get("revision", 1) < 3:
        old["settle_check"] = False
    if block.get("revision", 1) < 4:
        old["fit_check"] = False
    if block.get("revision", 1) < 5:
        old["depth_2d"] = False
    if block.get("revision", 1) < 6:
        old["slow_gate"] = False
    if block.get("revision", 1) < 7:
        old["hold_tv"] = 0.0
    return FilterParams(**{**old, **{k: v for k, v in block.items() if k in names}})


def settings_of(summary: Mapping[str, Any]) -> FilterParams:
    """The filter settings a recording's angles were computed with, from its summary.json.

    A summary without a "filtering" block was written before filtering existed: UNFILTERED.
    """
    block = summary.get("filtering")
    return UNFILTERED if not block else settings_from(block)


def smooth(
    x: np.ndarray,
    ok: np.ndarray,
    fs: float,
    params: FilterParams,
    still: np.ndarray | None = None,
    gates: slow_mod.Gates | None = None,
) -> np.ndarray:
    """Filter one keypoint series; frames not ``ok`` come back NaN.

    Args:
        x: (T, D) coordinates, metres; ok: (T,) bool, frames measured; fs: frames per second.
        params: the settings; still: (T,) bool, frames where the 2D evidence says the points are
            static (they get ``still_cutoff_hz``), or None; gates: (cutoff Hz, (T,) weight in
            [0, 1]) pairs, each blending in its lower cutoff in turn (``filtering_slow``).

    Returns:
        (T, D) filtered; NaN wherever ``ok`` is False.
    """
    x = np.asarray(x, dtype=float)
    out = np.full_like(x, np.nan)
    ok = ok & np.isfinite(x).all(axis=1)
    ramp = params.still_window // 2
    for a, b in segments(ok, params.max_gap):
        seg = _interpolate(np.where(ok[a:b, None], x[a:b], np.nan))
        seg = hampel(seg, params.hampel_window, params.hampel_sigmas)
        y = lowpass(seg, fs, params.cutoff_hz, params.order)
        for hz, weight in gates or []:  # a blend of zero-phase outputs is still zero phase
            if weight[a:b].any():
                y = y + weight[a:b, None] * (lowpass(seg, fs, hz, params.order) - y)
        if still is not None:
            for s, e in runs(still[a:b]):
                if e - s < params.still_window:
                    continue
                slow = still_lowpass(seg[s:e], fs, params.still_cutoff_hz, s == 0, e == b - a,
                                     params.still_window)  # fmt: skip
                # Ease in and out over half a window, so the joins do not jump (none at the
                # track's own ends: nothing to join).
                up = np.arange(1, e - s + 1) + (ramp if s == 0 else 0)
                down = np.arange(e - s, 0, -1) + (ramp if e == b - a else 0)
                w = np.minimum(1.0, np.minimum(up, down) / (ramp + 1))[:, None]
                y[s:e] = w * slow + (1 - w) * y[s:e]
        out[a:b] = y
    out[~ok] = np.nan
    return out


def filter_hand(
    hand: np.ndarray, image: np.ndarray, ok: np.ndarray, fs: float, params: FilterParams
) -> np.ndarray:
    """Filter the 21 hand keypoints relative to the wrist, finger by finger (2D-gated), then
    flatten the holds of its angles (``hold_tv``, step 6).

    Args:
        hand: (T, 21, 3) metres; image: (T, 21, 2) px; ok: (T,) bool frames measured.

    Returns:
        (T, 21, 3) wrist-relative filtered keypoints (wrist row zero); NaN where not ``ok``.
    """
    rel = hand - hand[:, :1]
    out = np.zeros_like(rel)
    out[~ok] = np.nan
    ok = ok & ~wrong_fit(image, ok, params)  # a wrong fit would pull its neighbours along
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no frame tracked: NaN palms
        palm3 = float(np.nanmedian(np.linalg.norm(rel[ok, 9], axis=-1)))
        palm2 = float(np.nanmedian(np.linalg.norm(image[ok, 9] - image[ok, 0], axis=-1)))
    for joints in FINGER_JOINTS.values():
        img, hold = image, np.zeros(len(rel), dtype=bool)
        if params.settle_check:
            settle = checks.settling(image, ok, joints, params.settle_tolerance,
                                     params.settle_frames, params.settle_window)  # fmt: skip
            img = np.where(settle[:, None, None], np.nan, image)  # still once settled
        still = close_holes(slow_mod.still_frames(img, joints, params.still_window,
                                                  params.still_tolerance, params.still_drift,
                                                  params.still_drift_px),
                            params.still_bridge)  # fmt: skip
        gates = None
        if params.slow_gate:  # before the mode check: it trusts the still stretches
            still, gates = slow_mod.finger_gates(img, joints, ok, still, fs, params)
        if params.settle_check:
            hold = checks.still_after(settle, still & ok)
        use = ok & ~hold  # settling frames do not enter the filter; they take its settled shape
        flat = rel[:, list(joints)].reshape(len(rel), -1)
        if params.mode_check:
            flat = reject_modes(
                np.where(use[:, None], flat, np.nan),
                (img[:, list(joints)] - img[:, :1]).reshape(len(rel), -1),
                still,
                palm3,
                palm2,
                params.mode_sigmas,
                params.mode_floor,
                params.mode_ratio,
                params.still_window,
            )
        y = checks.hold_back(smooth(flat, use, fs, params, still, gates), hold)
        out[:, list(joints)] = y.reshape(len(rel), -1, 3)
    if params.hold_tv > 0:  # step 6: the angles' holds
        raw = np.where(ok[:, None, None], rel, np.nan)
        for finger, joints in FINGER_JOINTS.items():
            chain = list(joints) if finger == "thumb" else [0, *joints]  # as the angles
            out[:, chain] = flatten_holds(out[:, chain], raw[:, chain], image[:, chain],
                                          params.hold_tv, params.hold_still * palm2,
                                          params.hold_span, params.hold_trend)  # fmt: skip
    return out


def filter_body(
    body: np.ndarray, image: np.ndarray, ok: np.ndarray, fs: float, params: FilterParams
) -> np.ndarray:
    """Filter the body keypoints, body (T, 8, 3) m, image (T, 8, 2) px, ok (T,) bool measured:
    ``smooth``, at ``body_cutoff_hz`` (then ``body_slower_hz``) where the 2D body loses nothing
    visible at it (``slow_gate``, ``filtering_slow.body_gates``).

    Returns:
        (T, 8, 3) filtered; NaN where not ``ok``.
    """
    gates = slow_mod.body_gates(image, ok, fs, params) if params.slow_gate else None
    return smooth(body.reshape(len(body), -1), ok, fs, params, gates=gates).reshape(body.shape)


def depth_doubts(
    hand: np.ndarray, image: np.ndarray, params: FilterParams, ok: np.ndarray | None = None
) -> np.ndarray:
    """(T, 5) bool, fingers (FINGER_JOINTS order) whose 3D model, hand (T, 21, 3) m, disagrees
    with the 2D image (T, 21, 2) px (``filtering_checks.depth_doubts``), or all five on frames
    of a wrong hand fit (``wrong_fit``) in the tracks of ok (T,) bool (default: every frame
    with a hand; pass ``filter_hand``'s, so both draw the same track boundaries)."""
    out = checks.depth_doubts(hand, image, params.min_judged, params.max_bone_change,
                              params.depth_2d)  # fmt: skip
    tracked = np.isfinite(hand).all(axis=(1, 2))
    out[wrong_fit(image, tracked if ok is None else ok & tracked, params)] = True
    return out


def wrong_fit(image: np.ndarray, ok: np.ndarray, params: FilterParams) -> np.ndarray:
    """(T,) bool, frames of a wrong hand fit in image (T, 21, 2) px, ok (T,) bool tracked."""
    if not params.fit_check:
        return np.zeros(len(image), dtype=bool)
    p = params
    return fit_doubts(image, ok, p.fit_window, p.fit_tol, p.fit_jump, p.fit_still)
