"""Checks of the hand tracking against its 2D image (issue 14, part of ``filtering``).

``depth_doubts``: fingers whose 3D model contradicts the image (their angles are not scored).

``settling``: when MediaPipe's hand track starts (or restarts after a lost frame), its first
frames are fitted from the palm detector's rough crop and converge over a few frames: on the
tuned clips mostly 1-3 frames, 4-5 for about one finger-track in 20; on one held-out clip 5,
the 2D little finger moving a palm length and its PIP 75° -> 120° on a hand that never moved.
The 2D converging says so: a frame whose 2D finger lies far from the shape of the frames just
after it, while every frame before it in the track did too, is settling.
``filtering.filter_hand`` replaces the settling frames of a finger that is still once settled
by its first settled (filtered) shape. A real movement in a track's first frames that stops by
then is taken for settling too: the 2D cannot tell them apart.
"""

from __future__ import annotations

import warnings

import numpy as np

from worker.pipeline.filtering_modes import runs
from worker.pipeline.pose.base import HAND_JOINTS

# Joints of each finger in HAND_JOINTS order (the wrist, 0, is the hand's origin).
FINGER_JOINTS: dict[str, tuple[int, ...]] = {
    finger: tuple(i for i, name in enumerate(HAND_JOINTS) if name.startswith(finger + "_"))
    for finger in ("thumb", "index", "middle", "ring", "little")
}
# Bones checked against the 2D image, per finger: (parent, child) joint pairs.
FINGER_BONES: dict[str, tuple[tuple[int, int], ...]] = {
    f: tuple(zip((0, *j[:-1]) if f != "thumb" else j[:-1], j[1:] if f == "thumb" else j,
                 strict=True))
    for f, j in FINGER_JOINTS.items()
}  # fmt: skip


def depth_doubts(
    hand: np.ndarray,
    image: np.ndarray,
    min_judged: float,
    max_bone_change: float,
    with_2d: bool = True,
) -> np.ndarray:
    """Fingers whose 3D model disagrees with the 2D image, per frame.

    Args:
        hand: (T, 21, 3) metres, camera-aligned axes (x right, y down, as the image);
            image: (T, 21, 2) px.
        min_judged, max_bone_change: see below (``FilterParams``).

    Returns:
        (T, 5) bool in FINGER_JOINTS order: True = doubtful. A finger is doubtful when one of
        its bones (a) points the other way in the image than its 3D model's projection does
        (both at least ``min_judged`` palm lengths long, so neither is pointing at the camera),
        or (b) has a 3D length more than ``max_bone_change`` away from its median over the
        recording (the model's depth for it jumped) and, with ``with_2d``, its 3D length's
        ratio to its median differs from its 2D length's (relative to the palm) by a factor of
        more than ``1 + max_bone_change`` too: the image did not see the change. The thumb's
        tip bone is foreshortened as it turns and MediaPipe's 3D length follows the image
        (p99 60-90 % off its median on clean real clips, 2D alike): not a depth jump.
    """
    T = len(hand)
    out = np.zeros((T, len(FINGER_BONES)), dtype=bool)
    if T == 0:
        return out
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames without a hand: all NaN
        palm3 = np.linalg.norm(hand[:, 9] - hand[:, 0], axis=-1)
        palm2 = np.linalg.norm(image[:, 9] - image[:, 0], axis=-1)
        for f, bones in enumerate(FINGER_BONES.values()):
            for p, c in bones:
                v3 = (hand[:, c] - hand[:, p])[:, :2]
                v2 = image[:, c] - image[:, p]
                n3, n2 = np.linalg.norm(v3, axis=-1), np.linalg.norm(v2, axis=-1)
                judged = (n3 > min_judged * palm3) & (n2 > min_judged * palm2)
                flipped = judged & ((v3 * v2).sum(-1) < 0)
                length = np.linalg.norm(hand[:, c] - hand[:, p], axis=-1)
                r3 = length / np.nanmedian(length)
                jump = np.abs(r3 - 1) > max_bone_change
                if with_2d:
                    r2 = n2 / palm2 / np.nanmedian(n2 / palm2)
                    jump &= np.abs(np.log(r3 / r2)) > np.log1p(max_bone_change)
                out[:, f] |= flipped | (jump & np.isfinite(length))
    return out


def settling(
    image: np.ndarray,
    ok: np.ndarray,
    joints: tuple[int, ...],
    tol: float,
    longest: int,
    window: int,
) -> np.ndarray:
    """(T,) bool: a finger's first frames of each track while its 2D fit still converges.

    Args:
        image: (T, 21, 2) px hand keypoints; ok: (T,) bool, frames tracked (a run of them is a
            track: any lost frame restarts MediaPipe's tracking).
        joints: the finger's joint indices (taken relative to the wrist).
        tol: a frame settles once its largest joint distance to the median 2D shape of the next
            ``window`` frames is at most this many palm lengths (wrist to middle MCP, the median
            over those frames); longest: at most this many frames per track are settling.

    Frame ``a + k`` of a track starting at ``a`` is settling when it and frames ``a .. a+k-1``
    all are, so a track whose first frame already fits is never touched, and neither is the
    middle of a track (a real movement there is never mistaken for settling).
    """
    out = np.zeros(len(image), dtype=bool)
    rel = image[:, list(joints)] - image[:, :1]
    palm = np.linalg.norm(image[:, 9] - image[:, 0], axis=-1)
    for a, b in runs(ok):
        for t in range(a, min(a + longest, b - window - 1)):
            after = slice(t + 1, t + 1 + window)
            far = np.linalg.norm(rel[t] - np.median(rel[after], axis=0), axis=-1).max()
            if not far > tol * np.median(palm[after]):  # NaN (no 2D) is not settling either
                break
            out[t] = True
    return out


def still_after(mask: np.ndarray, still: np.ndarray) -> np.ndarray:
    """(T,) bool: the runs of ``mask`` whose next frame is ``still`` (both (T,) bool)."""
    out = np.zeros_like(mask)
    for s, e in runs(mask):
        out[s:e] = e < len(mask) and bool(still[e])
    return out


def hold_back(y: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(T, D) ``y`` with each run of ``mask`` frames set to the first frame after the run
    (a run reaching the series' end is left as it is)."""
    out = y.copy()
    for s, e in runs(mask):
        if e < len(y):
            out[s:e] = y[e]
    return out


def noise_deg(raw: np.ndarray, filtered: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    """Per-angle noise figure: robust SD (1.4826 × MAD) of raw − filtered angles, degrees.

    Args:
        raw, filtered: (T, A) degrees (rows where either is NaN are ignored); names: A names.

    Returns:
        {name: degrees}; NaN where no frame has both.
    """
    resid = np.asarray(raw, dtype=float) - np.asarray(filtered, dtype=float)
    out: dict[str, float] = {}
    for i, name in enumerate(names):
        r = resid[:, i][np.isfinite(resid[:, i])]
        out[name] = (
            float(round(1.4826 * np.median(np.abs(r - np.median(r))), 2)) if r.size else np.nan
        )
    return out
