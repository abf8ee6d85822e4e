"""What the therapist is told next to a result: the plain-language warnings of one analysis.

Each says what is doubtful and what to do about it (calibration not applied, a low frame rate,
the arm outside the picture, another person in view, the other hand moving more); the analysis
(``analysis.analyze``) collects them, the artifacts store them, and a re-calibration replaces
the calibration one by its prefix.
"""

from __future__ import annotations

import numpy as np

from worker.pipeline import people, video
from worker.pipeline.camera import LOW_CONFIDENCE, Calibration
from worker.pipeline.kinematics import Angles
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence
from worker.pipeline.pose.follow import people_warnings

UNCALIBRATED = "Uncalibrated:"
LOW_CONFIDENCE_WARNING = "Low-confidence calibration"


def calibration_warning(angles: Angles, calibration: Calibration) -> str | None:
    """The warning about the calibration applied, if any (starts with one of the prefixes
    UNCALIBRATED / LOW_CONFIDENCE_WARNING, so it can be replaced after a re-calibration).

    Uncalibrated: says why (the untrusted estimate's reason, or why calibration failed) and the
    ways to fix it.
    """
    if not angles.calibrated:
        why = str(calibration.details.get("reason") or "").removeprefix("Not applied: ")
        because = f" {why[0].upper()}{why[1:]}" if why else ""
        if because and not because.endswith("."):
            because += "."
        return (
            f"{UNCALIBRATED} camera pitch unknown, so the trunk angle is relative to the camera, "
            f"not to gravity.{because} To calibrate: lay the printed marker flat on the table, "
            "click the box's four top-rim corners on the calibration frame, or use a saved "
            "camera setup (or record on the phone's capture page)."
        )
    if not calibration.trusted and calibration.confidence < LOW_CONFIDENCE:
        return (
            f"{LOW_CONFIDENCE_WARNING} ({calibration.method}, {calibration.confidence:.2f}); "
            "check the box outline or calibrate by hand."
        )
    return None


def frame_rate_warning(info: video.MediaInfo, video_params: video.VideoParams) -> str | None:
    """A warning when the recording has fewer frames per second than the analysis timeline
    (``VideoParams.fps``): decoding repeats frames to fill it, so speeds, cycle timing and
    smoothness rest on fewer real samples than the timeline shows."""
    if not 0 < info.fps < 0.9 * video_params.fps:
        return None
    return (
        f"The video has {info.fps:.0f} frames per second, fewer than the {video_params.fps:.0f} "
        f"the analysis uses: each frame counts about {video_params.fps / info.fps:.1f} times, so "
        "speeds, cycle times and smoothness are less exact. Record at 30 frames per second."
    )


# Above this share of the measured frames with the elbow or wrist beyond the picture's edge,
# the arm angles are mostly the pose model's prior (~a fifth: a few such frames are reaching).
ARM_OUTSIDE_SHARE = 0.2


def arm_in_picture(pose: PoseSequence) -> np.ndarray:
    """(T,) bool: the tested elbow and wrist (``pose.body_image``) lie inside the image
    (``pose.image_size``); False where either is missing."""
    w, h = pose.image_size
    pts = pose.body_image[:, [BODY_INDEX[f"{pose.hand}_{j}"] for j in ("elbow", "wrist")]]
    return np.asarray(((pts >= 0) & (pts < np.array([w, h]))).all(axis=(1, 2)))


def arm_outside_warning(pose: PoseSequence, angles: Angles) -> str | None:
    """A warning when, on many valid frames, the tested elbow or wrist lies outside the image.

    A single-person model places a joint beyond the frame's edge from its prior (with a
    visibility that can pass the threshold): nobody saw it there, so the elbow, wrist and
    shoulder angles on those frames are the model's guess. Measured on ../shared/media's
    thumbs-up clip: the elbow 30-64 px below the bottom edge on every valid frame of 4.5-7.5 s.

    Args:
        pose: image keypoints (T, 8, 2) px and ``image_size``; angles: its ``valid`` (T,).
    """
    w, h = pose.image_size
    if not angles.valid.any() or w <= 0 or h <= 0:
        return None
    share = float((~arm_in_picture(pose)[angles.valid]).mean())
    if share <= ARM_OUTSIDE_SHARE:
        return None
    return (
        f"On {share:.0%} of the measured frames the {pose.hand} elbow or wrist is outside the "
        "picture: the pose model guessed where it is, so the elbow, wrist and shoulder angles "
        "there are estimates, not measurements. Frame the whole arm, elbow included."
    )


def collect_warnings(
    pose: PoseSequence,
    angles: Angles,
    calibration: Calibration,
    found: people.PeopleResult | None = None,
) -> list[str]:
    """Plain-language warnings a therapist should see next to the result."""
    warnings: list[str] = []
    cal_warning = calibration_warning(angles, calibration)
    if cal_warning:
        warnings.append(cal_warning)
    if found is not None:  # who was measured (issue 10)
        warnings += people_warnings(found, pose)
    frac = float(angles.valid.mean()) if len(angles.valid) else 0.0
    if frac < 0.5:
        warnings.append(
            f"Only {frac:.0%} of frames were fully tracked; the arm or hand was often out of view "
            "or hidden. Results rest on few frames."
        )
    other = sum(n.startswith("another person") for n in pose.notes)
    if other > 0.05 * len(pose):
        warnings.append(f"Another person was in view in {other} frames; those frames are excluded.")
    wrong = wrong_hand_suspected(pose)
    if wrong:
        warnings.append(wrong)
    outside = arm_outside_warning(pose, angles)
    if outside:
        warnings.append(outside)
    return warnings


def wrong_hand_suspected(pose: PoseSequence) -> str | None:
    """A warning when the other wrist travelled much further than the tested one."""

    def path_len(side: str) -> float:
        xy = pose.body_image[:, BODY_INDEX[f"{side}_wrist"]]
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        return float(np.nansum(steps))

    other = "left" if pose.hand == "right" else "right"
    tested_len, other_len = path_len(pose.hand), path_len(other)
    if other_len > 2.0 * tested_len and other_len > 0:
        return (
            f"The {other} hand moved {other_len / max(tested_len, 1e-6):.1f}× more than the "
            f"{pose.hand} hand: was the {other} hand the one tested? If so, re-run with that hand."
        )
    return None
