"""The automatic calibration policy: what runs when nobody chose a method, and when to trust it.

A recording nobody calibrated by hand gets the phone's gravity when it was recorded on the
capture page (``device``), else the box method (``auto``), else the printed marker (``marker``):
``AUTOMATIC_METHODS``, in that order; the first *trusted* result wins. Every method scores its
result in [0, 1] and says whether it is ``trusted``:

- box: confidence >= ``AUTO_TRUST_CONFIDENCE`` (chosen by measurement on rendered scenes of
  known pitch, ``bench/bench_calibration_trust.py``: trusted results have a 95th-percentile
  pitch error <= 3°; the edge support it rests on is judged by ``support_ramp``: how much
  edges can say for this mask source, box size and pitch), the box kept in at least
  ``MIN_KEPT_FRAMES`` frames and half of those sampled (consistent across frames), and a
  plausible camera (``plausible``); a borderline confidence (``SPREAD_BAND``) is enough when
  fits to single frames agree on the pitch (``spread.frame_pitch_spread`` <=
  ``BOX_MAX_SPREAD_DEG``, when the caller measured it); a lower one is enough when the edge fit
  restarted from poses a few degrees off comes back to the same pitch (``restarts``, within
  ``RESTART_MAX_DEG``: the edges pin the pose down) and moved it little from the silhouette's
  (the first ``RESTART_COUNT`` restarts); a confident one is refused when those restarts settle
  further than ``CONFIDENT_RESTART_MAX_DEG`` away;
- marker: found in at least ``MIN_KEPT_FRAMES`` frames and half of those searched, its per-frame
  pitch steady (spread <= ``MARKER_MAX_SPREAD_DEG``), an unambiguous pose, and a plausible camera.

An untrusted estimate is never applied (``camera.withheld``): the recording is analysed in the
camera frame and the page asks for the marker, the corners or a camera setup.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from worker.pipeline.camera import Calibration
from worker.pipeline.errors import CalibrationError

if TYPE_CHECKING:
    from worker.pipeline.calibration.methods import CalibrationParams
    from worker.pipeline.video import MediaInfo

# The box first; a printed marker if the box is not found. ``device`` (the phone's gravity)
# runs before both when the recording carries gravity samples (``analyze_file.calibrate``).
AUTOMATIC_METHODS = ("auto", "marker")

# Chosen on the tuning scenes (seeds 0-119 of ``scenes.WIDE``, 4 frames; held-out seeds 100000+
# untouched), with the learned mask on wooden tables (``wood``): 0.4 is the lowest confidence
# whose trusted results have a 95th-percentile |pitch error| <= 3° there (2.7°, but a 5.2°
# worst case); one step (0.1) of margin: p95 2.5°, max 3.8°, 41 of 120 trusted.
# Tried and not kept: a stricter rule for boxes cut by the frame (CUT_FACTOR 0.5, threshold
# 0.35: 44 of 120 on tuning, p95 2.6°) let two whole wooden-table boxes 3.0° and 8.8° off
# into the held-out trusted set (bench/bench_calibration_trust.py).
# With the edge refinement (``boxedges``), re-measured on the tuning scenes (seeds 0-119, 6
# frames) and the earlier held-out block 100000-100039 (seen before, so tuned on too): the edge
# support replaces the silhouette's pitch tolerance (a refined pitch no longer rests on the
# silhouette alone). Support >= 0.5 was right (<= 3°) on all but one; below 0.35 most were
# wrong. Zero at 0.35, full at 0.55, the same 0.5 threshold: 80 of 160 trusted, p95 2.4°,
# max 4.0°; a flat region (0.3-0.4 / 0.5-0.6 / threshold 0.4-0.6 give 77-81).
AUTO_TRUST_CONFIDENCE = 0.5
EDGE_SUPPORT_ZERO = 0.35
EDGE_SUPPORT_FULL = 0.55
# The ramp follows how much the edges can say (``support_ramp``). Chosen on tuning seeds 0-599
# (6 frames; no held-out seed): with one ramp for all, 313 of 600 trusted but one 11.4° off (a
# learned mask on a box 9 % of the frame, 57° steep). Relaxed where the colour mask found the box
# below RELAXED_MAX_PITCH_DEG, or the learned mask found a big one; strict for a learned mask on
# a small box: 370 of 600 trusted, p95 1.9°, max 3.3°. Flat: pitch limit 44-50°, big 0.25-0.40,
# small 0.10-0.20, relaxed zero 0.28-0.32 / full 0.40-0.45, strict zero 0.38-0.45 (or never)
# give 337-377 trusted, all within 3.3°. The edges: a 52° limit lets in a 5.1° error, big 0.22
# a 5.8° one, small 0.09 or no strict ramp the 11.4° one (one scene each).
EDGE_SUPPORT_RELAXED = (0.30, 0.40)
EDGE_SUPPORT_STRICT = (0.40, 0.60)
RELAXED_MAX_PITCH_DEG = 48.0
LEARNED_BIG_AREA = 0.30
LEARNED_SMALL_AREA = 0.12
TOLERANCE_FULL_DEG = 2.0
TOLERANCE_ZERO_DEG = 6.0
CUT_FACTOR = 0.75
MIN_KEPT_FRAMES = 3
MIN_KEPT_FRAC = 0.5
MARKER_MAX_SPREAD_DEG = 3.0
# A borderline box estimate (confidence in SPREAD_BAND) is trusted when fits to single frames
# agree (``spread.frame_pitch_spread`` <= BOX_MAX_SPREAD_DEG). Chosen on the tuning scenes
# (seeds 0-119, 4 frames): there the right ones spread 1.0-1.3°, the nearest wrong one 2.0°.
SPREAD_BAND = (0.3, AUTO_TRUST_CONFIDENCE)
BOX_MAX_SPREAD_DEG = 1.5
MARKER_MAX_AMBIGUITY = 0.85
# A box estimate below AUTO_TRUST_CONFIDENCE (but not below RESTART_MIN_CONFIDENCE) is trusted
# when the edge fit, restarted from poses a few degrees off (``restarts``), comes back to the
# same pitch (within RESTART_MAX_DEG) and the edges moved the pitch little from the silhouette
# fit's (RESTART_MAX_SHIFT_DEG): a wrong mask gives a stable fit too, but one the edges had to
# drag away from the silhouette. Chosen on tuning seeds 0-357 and 400-559 (518 scenes, 6 frames;
# no held-out seed): 333 trusted before (64 %), 376 now (73 %), p95 2.1°, max 3.8°. Wrong fits
# the restarts alone let in: 6.5° and 4.4° off at confidence 0.00 and 0.02; 6.5° and 4.0° off
# with the pitch moved 3.9° and 6.0° from the silhouette's; the nearest one over 4° that passes
# both, 9.2° off, restarted 1.7° apart (a 2.0° limit lets it in; 1.5° trusts 387, 75 %).
# Held-out seeds 100360-100439, looked at once: 56 of 80 trusted (51 on confidence, 1 on the
# spread, 4 on the restarts, those 4 within 2.8°); one 31° off restarted 1.1° apart (1.5° would
# have trusted it).
RESTART_MAX_DEG = 1.0
RESTART_MAX_SHIFT_DEG = 3.0
RESTART_MIN_CONFIDENCE = 0.05
# Every estimate the restarts decide runs only the first RESTART_COUNT of ``restarts`` (the
# silhouette fit ±6°, each stopping the rest once it settles more than RESTART_MAX_DEG away), so
# that the worst case (a borderline one: spread, then restarts) stays within the 10 % of pose time
# a calibration may take (``bench/bench_calibration.py``). Chosen on tuning seeds 0-357 and
# 400-559 (518 scenes, all four restarts of every scene that needs them measured:
# ``bench_calibration_trust.py --restart-all``; no held-out seed): 381 trusted (four below the
# band and two in it: 380; four everywhere: 376), median 0.6°, p95 2.1°, max 3.8°, the same seven
# over 3° as with four. The wrong fit (> 4° off) nearest to passing, 9.2° off, restarts 1.5° apart
# with two (1.7° with four); the next, 5.7° off, 2.4° with either. Not kept: one restart, or any
# other pair but (start -6°, refined +4°) (381 too): a 5.0-9.2° error let in; the restarts
# instead of the spread in the band: 373. Timed (bench, load 2.9, pose 25 ms/frame): two
# restarts 7.3 % of pose time (four: 9.8 %), spread then two 9.6 %. Held-out seeds
# 100440-100519, looked at once with two in the band only: 60 of 80 trusted, median 0.6°, p95
# 2.0°, max 2.4°; 100520-100599, looked at once with two everywhere: 61 of 80 (56 on confidence,
# 2 on the spread, 3 on the restarts, those within 0.6°), median 0.5°, p95 1.8°, max 4.9° (on
# confidence alone).
# Re-timed with the fits' inner loops compiled (``kernels``; the same fits: 200 tuning scenes
# gave the same verdicts, pitches within 1e-13°): on one machine in one minute (load ~5, pose
# 29-36 ms/frame), the worst case (spread, then two restarts) took 1.95-1.98 s instead of
# 3.67-3.93 s: 4.1-4.5 % of pose time instead of 9.5-9.8 %; two restarts 0.36-0.45 s.
RESTART_COUNT = 2
# Confident estimates got no restarts at first (on 758 tuning scenes the check cost ~50 right
# fits and ~0.9 s before the restarts were compiled; the restarts' median as the estimate fixed
# nothing: git history of 2026-12-15 has the numbers).
# Confident estimates now run the same two restarts (early stop included) as a check: one whose
# restarts settle more than CONFIDENT_RESTART_MAX_DEG away is refused. Held-out blocks kept
# letting in one fit trusted on confidence alone over 4° off (100360: 5.5°, 100520: 4.9°, 100600:
# 4.7°). Re-measured on tuning seeds 0-799 (6 frames, all four restarts of the 494 trusted on
# confidence, ``--confident --restart-all``; no held-out seed; none over 4° there now): 1.0° (the
# low-confidence path's limit) refuses 4 of the 6 over 3° and 10 of the 23 over 2°, and 43 right
# ones (586 -> 539 of 800 trusted, p95 2.05 -> 1.94°); 1.5°: 2 of 6, 7 of 23, 28 right. Not kept:
# the refined fit ±4° instead (1.0°: 3 of 6, 6 of 23, 22 right), chosen on six fits; the
# restarts' median as the estimate where they agree (median |e| 0.58 -> 0.57°, the same max).
# Fresh held-out blocks, rule frozen, once each: 100680-100759 57 -> 51 of 80 trusted, max 4.8 ->
# 4.0°; 100760-100839 64 -> 58, max 5.4 -> 2.6°: the fit over 4° refused in both, with 5 and 4
# right ones (coverage 64 % and 72 %, under the 75 %: trust before coverage). A restart
# that would start far from the estimate is skipped (``restarts.RESTART_MAX_START_DEG``).
CONFIDENT_RESTART_MAX_DEG = 1.0

# The range a BBT camera uses: level to steeply down, nearly level side to side. A few degrees
# of slack keep an accurate estimate at the edge of the range from being refused.
PLAUSIBLE_PITCH_DEG = (-2.0, 62.0)
PLAUSIBLE_ROLL_DEG = 10.5

FIXES = (
    "lay the printed marker flat on the table, click the box's four top-rim corners on the "
    "frame, or use a saved camera setup"
)


def plausible(pitch_deg: float, roll_deg: float) -> list[str]:
    """Why a camera pitch/roll (degrees) is not one a BBT recording uses; [] when plausible."""
    problems = []
    lo, hi = PLAUSIBLE_PITCH_DEG
    if not lo <= pitch_deg <= hi:
        problems.append(f"a pitch of {pitch_deg:.0f}° is outside the 0–60° down a BBT camera uses")
    if abs(roll_deg) > PLAUSIBLE_ROLL_DEG:
        problems.append(f"a roll of {roll_deg:.0f}° is far from level (within ±10° expected)")
    return problems


def verdict(method: str, problems: list[str], confidence: float, evidence: str = "") -> str:
    """The plain-language ``reason`` of a trusted (no problems) or untrusted estimate;
    ``evidence``: what else a trusted one rests on, said after its confidence."""
    what = {"auto": "the box", "marker": "the printed marker", "device": "the phone's gravity"}
    source = what.get(method, method)
    if not problems:
        more = f"; {evidence}" if evidence else ""
        return f"Applied: measured from {source} (confidence {confidence:.2f}{more})."
    return f"Not applied: the estimate from {source} is not trusted: " + "; ".join(problems) + "."


def needs_spread(confidence: float) -> bool:
    """Whether a box estimate of this confidence is borderline: the per-frame spread decides."""
    return SPREAD_BAND[0] <= confidence < SPREAD_BAND[1]


def needs_restarts(confidence: float, silhouette_shift_deg: float) -> bool:
    """Whether the edge-fit restarts (``restarts``) decide a box estimate.

    Args:
        confidence: ``box_confidence``; one in [``RESTART_MIN_CONFIDENCE``,
            ``AUTO_TRUST_CONFIDENCE``) needs them to be trusted, a confident one (at least
            ``AUTO_TRUST_CONFIDENCE``) to stay trusted (``CONFIDENT_RESTART_MAX_DEG``).
        silhouette_shift_deg: how far the edge refinement moved the pitch from the
            silhouette fit's (degrees); limits only the low-confidence ones.
    """
    if confidence >= AUTO_TRUST_CONFIDENCE:
        return True
    return (confidence >= RESTART_MIN_CONFIDENCE
            and abs(silhouette_shift_deg) <= RESTART_MAX_SHIFT_DEG)  # fmt: skip


def restart_limit(confidence: float) -> float:
    """How far (degrees) the restarts of a box estimate of this confidence may settle from it
    and it still be trusted: ``RESTART_MAX_DEG`` below ``AUTO_TRUST_CONFIDENCE``,
    ``CONFIDENT_RESTART_MAX_DEG`` at or above it."""
    return CONFIDENT_RESTART_MAX_DEG if confidence >= AUTO_TRUST_CONFIDENCE else RESTART_MAX_DEG


def box_trust(
    confidence: float, kept: int, sampled: int, pitch_deg: float, roll_deg: float,
    frame_spread_deg: float | None = None, restart_spread_deg: float | None = None,
    silhouette_shift_deg: float = 0.0,
) -> list[str]:  # fmt: skip
    """Why a box estimate is not trusted; [] when it is.

    Args:
        confidence: ``box_confidence``, [0, 1].
        kept: frames whose box mask passed the paper's filter; sampled: frames looked at.
        pitch_deg, roll_deg: the estimate, degrees.
        frame_spread_deg: spread of the pitches fitted to single frames (degrees), measured
            for borderline confidences (``needs_spread``); None = not measured.
        restart_spread_deg: how far the edge-fit restarts settled from the estimate
            (``restarts.restart_spread``, degrees), measured where ``needs_restarts``; None =
            not measured (a confident estimate is then trusted on its confidence).
        silhouette_shift_deg: the edge-refined pitch minus the silhouette fit's, degrees.
    """
    problems = []
    if kept < MIN_KEPT_FRAMES or kept < MIN_KEPT_FRAC * sampled:
        problems.append(f"the box was seen consistently in only {kept} of {sampled} frames")
    steady = (frame_spread_deg is not None and needs_spread(confidence)
              and frame_spread_deg <= BOX_MAX_SPREAD_DEG)  # fmt: skip
    restarted = restart_spread_deg is not None and needs_restarts(confidence, silhouette_shift_deg)
    pinned = (restarted and restart_spread_deg is not None
              and restart_spread_deg <= restart_limit(confidence))  # fmt: skip
    if confidence >= AUTO_TRUST_CONFIDENCE and restarted and not pinned:
        problems.append(
            f"the edge fit, restarted from a few degrees off, settles up to "
            f"{restart_spread_deg:.1f}° away ({CONFIDENT_RESTART_MAX_DEG:.1f}° allowed)"
        )
    if confidence < AUTO_TRUST_CONFIDENCE and not (steady or pinned):
        problems.append(
            f"the fitted box does not match what was found well enough (confidence "
            f"{confidence:.2f}, {AUTO_TRUST_CONFIDENCE:.2f} needed"
            + (f"; fits to single frames differ by {frame_spread_deg:.1f}°"
               if frame_spread_deg is not None and needs_spread(confidence) else "")
            + (f"; the edge fit, restarted, settles up to {restart_spread_deg:.1f}° away)"
               if restarted and restart_spread_deg is not None else ")")
        )  # fmt: skip
    return problems + plausible(pitch_deg, roll_deg)


def marker_trust(
    found: int, searched: int, spread_deg: float | None, ambiguity: float, pitch_deg: float,
    roll_deg: float,
) -> list[str]:  # fmt: skip
    """Why a marker estimate is not trusted; [] when it is.

    Args:
        found: frames the marker was found in; searched: frames looked at.
        spread_deg: spread (max − min) of the per-frame pitch, degrees; None from one frame
            (then the found count decides).
        ambiguity: best / second-best PnP error (near 1 = two poses fit equally).
        pitch_deg, roll_deg: the estimate, degrees.
    """
    problems = []
    if found < MIN_KEPT_FRAMES or found < MIN_KEPT_FRAC * searched:
        problems.append(f"a marker was found in only {found} of {searched} frames")
    if spread_deg is not None and spread_deg > MARKER_MAX_SPREAD_DEG:
        problems.append(f"its pose changed by {spread_deg:.0f}° between frames")
    if ambiguity > MARKER_MAX_AMBIGUITY:
        problems.append("it is too small or too flat in the image for one clear pose")
    return problems + plausible(pitch_deg, roll_deg)


def support_ramp(
    pitch_deg: float | None, area_frac: float, learned_mask: bool = False
) -> tuple[float, float]:
    """The edge support (zero, full) of the box confidence's ramp for this fit.

    Edge support says less where chance edges are many or the fit has few edges to rest on. The
    learned mask (``boxnet``) takes over where the colour prior took a wooden table for the box:
    the table's grain puts edges everywhere, and the mask is coarser; on a small box (under
    ``LEARNED_SMALL_AREA`` of the frame) a support that looks fair is often chance, so more is
    needed. A steep camera (``RELAXED_MAX_PITCH_DEG`` or more) foreshortens the top rims, which
    fit several pitches. Elsewhere (the colour mask, or a learned mask on a box of at least
    ``LEARNED_BIG_AREA``, below that pitch) less support is enough.

    Args:
        pitch_deg: the estimated pitch, degrees; None = not known (the default ramp).
        area_frac: fraction of the image the voted box mask covers, [0, 1].
        learned_mask: the box mask is the learned one (``colour_prior_took_table``).

    Returns:
        (zero, full): no confidence at ``zero`` support or less, full at ``full`` or more.
    """
    if learned_mask and area_frac < LEARNED_SMALL_AREA:
        return EDGE_SUPPORT_STRICT
    moderate = pitch_deg is not None and pitch_deg < RELAXED_MAX_PITCH_DEG
    if moderate and (not learned_mask or area_frac >= LEARNED_BIG_AREA):
        return EDGE_SUPPORT_RELAXED
    return EDGE_SUPPORT_ZERO, EDGE_SUPPORT_FULL


def box_confidence(
    fit_confidence: float,
    kept_frac: float,
    cut_by_frame: bool,
    area_frac: float,
    pitch_tolerance_deg: float = TOLERANCE_FULL_DEG,
    edge_support: float | None = None,
    pitch_deg: float | None = None,
    learned_mask: bool = False,
) -> float:
    """Confidence of the box method.

    Measured on rendered scenes (``bench/bench_calibration_trust.py``): a good silhouette fit
    alone does not mean a right pitch (steep cameras fit many pitches equally well); the pitch
    profile's tolerance does separate them, so it weighs most. A fit refined on the image's
    edges (``boxedges``) is judged by its edge support instead: how many of the model's visible
    edges lie on an image edge.

    Args:
        fit_confidence: the point-map source's own confidence, [0, 1].
        kept_frac: fraction of the sampled frames that passed the mask filter, [0, 1]; below
            30 % the box was seen consistently too rarely to be sure of it.
        cut_by_frame: the voted box mask touches the image border.
        area_frac: fraction of the image the voted box mask covers, [0, 1].
        pitch_tolerance_deg: the fit's pitch tolerance (``boxfit.BoxFit``): full confidence at
            ``TOLERANCE_FULL_DEG`` or less, none at ``TOLERANCE_ZERO_DEG`` or more; used when
            ``edge_support`` is None.
        edge_support: the edge-refined fit's support (``boxedges.EdgeFit.support``), [0, 1]:
            none at the ramp's zero or less, full at its full or more (``support_ramp``;
            ``EDGE_SUPPORT_ZERO`` / ``EDGE_SUPPORT_FULL`` when the pitch is not given).
        pitch_deg: the estimated pitch, degrees, for ``support_ramp``; None = not known.
        learned_mask: the box mask is the learned one, for ``support_ramp``.

    Returns:
        Confidence in [0, 1].
    """
    confidence = float(fit_confidence * min(1.0, kept_frac / 0.3))
    if edge_support is None:
        span = TOLERANCE_ZERO_DEG - TOLERANCE_FULL_DEG
        confidence *= float(np.clip((TOLERANCE_ZERO_DEG - pitch_tolerance_deg) / span, 0.0, 1.0))
    else:
        zero, full = support_ramp(pitch_deg, area_frac, learned_mask)
        confidence *= float(np.clip((edge_support - zero) / (full - zero), 0.0, 1.0))
    if cut_by_frame:
        confidence *= CUT_FACTOR  # the box runs out of the frame: fewer edges constrain the fit
    if area_frac > 0.6:
        confidence = 0.0  # "box" fills the frame: the table or the wall was taken for it
    return confidence


def marker_confidence(found_frac: float, ambiguity: float, side_px: float) -> float:
    """Confidence of the marker method.

    Confident when the marker is seen often, big enough in the image and its planar pose is
    unambiguous. A marker a few tens of pixels wide still gives the pitch (±1°) but hardly the
    roll: its perspective distortion, which the roll rests on, is below a pixel.

    Args:
        found_frac: fraction of the searched frames the marker was found in, [0, 1].
        ambiguity: best / second-best PnP reprojection error, [0, 1] (near 1 = ambiguous).
        side_px: the marker's mean side length in the image, pixels.

    Returns:
        Confidence in [0, 1].
    """
    return (min(1.0, found_frac / 0.2) * float(np.clip((1.0 - ambiguity) / 0.5, 0.2, 1.0))
            * min(1.0, side_px / 60.0))  # fmt: skip


def corners_confidence(focal_source: str) -> float:
    """Confidence of clicked corners: full, unless the focal length was only a prior guess."""
    return 1.0 if focal_source != "prior" else 0.7


def calibrate_automatically(
    path: str | Path, info: MediaInfo | None = None, params: CalibrationParams | None = None
) -> Calibration:
    """The calibration a recording gets when nobody chose one: each of AUTOMATIC_METHODS in
    turn; the first trusted result, else the most confident untrusted one (for the page to
    show; it is not applied).

    Args:
        path: a recording or a still image.
        info: its ``video.probe`` result; probed when None.
        params: backends, thresholds and sampling.

    Raises:
        CalibrationError: with the box method's reason, when every method fails.
    """
    # Through the package's public entry point, so that each try is the ``calibrate_video``
    # that callers see (and may wrap, as the job tests do).
    from worker.pipeline import calibration

    reasons: dict[str, str] = {}
    untrusted: list[Calibration] = []
    for method in AUTOMATIC_METHODS:
        try:
            cal = calibration.calibrate_video(path, info, method, params)
        except CalibrationError as exc:
            reasons[method] = exc.reason
            continue
        if cal.trusted:
            return cal
        untrusted.append(cal)
    if untrusted:
        return max(untrusted, key=lambda c: c.confidence)
    raise CalibrationError(reasons[AUTOMATIC_METHODS[0]])
