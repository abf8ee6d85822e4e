"""Pictures of an analysis: skeleton overlays on frames (faces blurred) and the angle time-series
plot."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from worker.pipeline import faces
from worker.pipeline.kinematics import ANGLE_NAMES, Angles
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence

_BODY_EDGES = [
    ("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"),
    ("left_shoulder", "left_hip"), ("right_shoulder", "right_hip"),
    ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
    ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
]  # fmt: skip
_HAND_EDGES = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (0, 9), (9, 10),
               (10, 11), (11, 12), (0, 13), (13, 14), (14, 15), (15, 16), (0, 17), (17, 18),
               (18, 19), (19, 20), (5, 9), (9, 13), (13, 17)]  # fmt: skip


def draw_overlay(
    rgb: np.ndarray, body_image: np.ndarray, hand_image: np.ndarray, full_size: tuple[int, int]
) -> np.ndarray:
    """Draw body (8, 2) and hand (21, 2) keypoints, given in full-size pixels, on ``rgb``.

    Args:
        rgb: (h, w, 3) uint8, possibly downscaled from ``full_size`` = (width, height).

    Returns:
        (h, w, 3) uint8 copy with the skeleton drawn.
    """
    out = rgb.copy()
    s = out.shape[1] / full_size[0]
    thick = max(2, round(out.shape[1] / 320))

    def pt(p: np.ndarray) -> tuple[int, int] | None:
        return (round(p[0] * s), round(p[1] * s)) if np.isfinite(p).all() else None

    for a, b in _BODY_EDGES:
        pa, pb = pt(body_image[BODY_INDEX[a]]), pt(body_image[BODY_INDEX[b]])
        if pa and pb:
            cv2.line(out, pa, pb, (60, 200, 255), thick, cv2.LINE_AA)
    for i, j in _HAND_EDGES:
        pa, pb = pt(hand_image[i]), pt(hand_image[j])
        if pa and pb:
            cv2.line(out, pa, pb, (255, 120, 40), max(1, thick - 1), cv2.LINE_AA)
    for p in list(body_image) + list(hand_image):
        q = pt(p)
        if q:
            cv2.circle(out, q, thick + 1, (255, 255, 255), -1, cv2.LINE_AA)
    return out


def save_overlays(
    folder: Path,
    previews: list[tuple[int, np.ndarray]],
    pose: PoseSequence,
    valid: np.ndarray,
    count: int = 4,
    faces_params: faces.FaceBlurParams | None = None,
) -> list[str]:
    """Write up to ``count`` overlay PNGs, faces blurred (``write_overlays``); their names."""
    return [name for name, _ in write_overlays(folder, previews, pose, valid, count, faces_params)]


def spread_choice(candidates: Sequence[int], valid: np.ndarray, count: int) -> list[int]:
    """Up to ``count`` of the sorted frame indices ``candidates``, tracked frames first, each
    group evenly spread over its span (not its first frames: a recording whose tracking starts
    late would show only its start); returned sorted."""
    tracked = [i for i in candidates if valid[i]]
    rest = [i for i in candidates if not valid[i]]
    chosen: list[int] = []
    for group in (tracked, rest):
        k = min(count - len(chosen), len(group))
        if k > 0:
            chosen += [group[j] for j in np.linspace(0, len(group) - 1, k).round().astype(int)]
    return sorted(chosen)


def write_overlays(
    folder: Path,
    previews: list[tuple[int, np.ndarray]],
    pose: PoseSequence,
    valid: np.ndarray,
    count: int = 4,
    faces_params: faces.FaceBlurParams | None = None,
    extra_regions: Mapping[int, Sequence[faces.Box]] | None = None,
) -> list[tuple[str, int]]:
    """Write up to ``count`` overlay PNGs, preferring fully tracked frames, every face blurred.

    Faces are blurred before the skeleton is drawn (the drawing stays sharp): those the face
    detectors find, the patient's head derived from the frame's body keypoints, and
    ``extra_regions`` (frame index -> boxes in full-size pixels, e.g. other people's heads).

    Args:
        previews: (frame index, (h, w, 3) uint8 RGB) pairs, possibly downscaled.
        faces_params: face detection and blurring (``params.enabled`` False: no blurring).

    Returns:
        (file name, number of regions blurred) per image written.
    """
    folder.mkdir(parents=True, exist_ok=True)
    params = faces_params or faces.FaceBlurParams()
    by_index = {i: rgb for i, rgb in previews if i < len(pose)}
    written: list[tuple[str, int]] = []
    for i in spread_choice(sorted(by_index), valid, count):
        rgb = by_index[i]
        s = rgb.shape[1] / pose.image_size[0]
        heads = [faces.head_box(pose.body_image[i], s)]
        heads += [faces.scale_box(b, s) for b in (extra_regions or {}).get(i, ())]
        plain = replace(params, verify=False)  # checked below, with the skeleton drawn
        rgb, regions = faces.blur_faces(rgb, [h for h in heads if h is not None], plain)
        img = draw_overlay(rgb, pose.body_image[i], pose.hand_image[i], pose.image_size)
        if params.enabled and params.verify:
            again = faces.recheck(img, rgb, regions, params)
            if again is not rgb:
                img = draw_overlay(again, pose.body_image[i], pose.hand_image[i], pose.image_size)
        name = f"frame_{i:05d}.png"
        cv2.imwrite(str(folder / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        written.append((name, len(regions)))
    return written


def plot_angles(path: Path, angles: Angles, title: str = "") -> None:
    """Plot the 18 angle series (invalid frames blank) to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vals = np.where(angles.valid[:, None], angles.values, np.nan)
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for i, name in enumerate(ANGLE_NAMES):
        ax = axes[0] if i < 14 else axes[1]
        ax.plot(angles.times_s, vals[:, i], lw=0.9, label=name)
    axes[0].set_ylabel("finger angle (°)")
    axes[1].set_ylabel("arm / trunk angle (°)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.legend(fontsize=6, ncol=7 if ax is axes[0] else 4, loc="upper right")
        ax.grid(alpha=0.3)
    fig.suptitle(title or "Joint angles (blank = frame not tracked)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
