"""The calibration overlay: what a therapist checks a calibration by, at a glance.

Every method stores the overlay in ``Calibration.details`` (JSON, image pixels):
``image_size`` [w, h], ``focal_px``, ``horizon_px`` (two points of the horizon line, or empty)
and ``box_corners_px`` (the fitted or clicked top rim, or empty); the marker method adds
``marker_corners_px``. ``draw_calibration`` paints them over the frame: a wrong pitch shows as
an outline off the box's rim and a horizon that is not level with the room.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.calibration.normals import up_vector
from worker.pipeline.camera import Calibration, intrinsics

OUTLINE_RGB = (0, 220, 255)
HORIZON_RGB = (255, 200, 0)


def horizon_line(
    pitch_deg: float, roll_deg: float, focal_px: float, size: tuple[int, int]
) -> list[list[float]]:
    """The horizon (vanishing line of horizontal planes) as two image points [[x, y], [x, y]].

    Args:
        pitch_deg, roll_deg: camera orientation, degrees (``camera`` convention).
        focal_px: focal length, pixels; the principal point is the image centre.
        size: (width, height) pixels.

    Returns:
        The line l = K^-T · up_cam at x = 0 and x = w − 1, pixels rounded to 0.1 (the points may
        lie outside the image when the camera looks steeply down); empty when it is vertical.
    """
    w, _ = size
    line = np.linalg.inv(intrinsics(focal_px, size)).T @ up_vector(pitch_deg, roll_deg)
    a, b, c = line
    if abs(b) < 1e-12:
        return []
    return [[0.0, round(float(-c / b), 1)], [float(w - 1), round(float(-(a * (w - 1) + c) / b), 1)]]


def overlay_details(
    pitch_deg: float,
    roll_deg: float,
    focal_px: float,
    size: tuple[int, int],
    outline_px: np.ndarray | None = None,
) -> dict[str, Any]:
    """The overlay entries of ``Calibration.details`` (see the module docstring).

    Args:
        pitch_deg, roll_deg: the calibration, degrees.
        focal_px: focal length used, pixels.
        size: (width, height) of the frame, pixels.
        outline_px: (4, 2) top-rim corners, pixels, or None.
    """
    return {
        "image_size": [int(size[0]), int(size[1])],
        "focal_px": round(float(focal_px), 1),
        "horizon_px": horizon_line(pitch_deg, roll_deg, focal_px, size),
        "box_corners_px": [] if outline_px is None else np.round(outline_px, 1).tolist(),
    }


def draw_calibration(rgb: np.ndarray, cal: Calibration) -> np.ndarray:
    """A copy of ``rgb`` (H, W, 3) uint8 with the box outline, the horizon and a caption.

    Coordinates in ``cal.details`` refer to ``details["image_size"]``; they are scaled when the
    frame has another size (e.g. a preview).
    """
    import cv2  # drawing only; the horizon maths above must stay light for the web process

    out = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    h, w = out.shape[:2]
    size = cal.details.get("image_size") or [w, h]
    sx, sy = w / float(size[0]), h / float(size[1])
    thick = max(1, round(max(h, w) / 400))
    for key in ("box_corners_px", "marker_corners_px"):
        corners = cal.details.get(key) or []
        if len(corners) == 4:
            pts = np.round(np.asarray(corners, float) * [sx, sy] * 16).astype(np.int32)
            cv2.polylines(out, [pts], True, OUTLINE_RGB, thick, cv2.LINE_AA, shift=4)
    horizon = cal.details.get("horizon_px") or []
    if len(horizon) == 2:
        (x0, y0), (x1, y1) = horizon
        a = (round(x0 * sx * 16), round(y0 * sy * 16))
        b = (round(x1 * sx * 16), round(y1 * sy * 16))
        cv2.line(out, a, b, HORIZON_RGB, thick, cv2.LINE_AA, shift=4)
    if cal.pitch_deg is not None:
        text = (f"pitch {cal.pitch_deg:.1f} deg  roll {cal.roll_deg:.1f} deg  "
                f"({cal.method}, confidence {cal.confidence:.2f})")  # fmt: skip
        scale = max(0.4, max(h, w) / 1600)
        org = (10, 10 + round(22 * scale))
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2,
                    cv2.LINE_AA)  # fmt: skip
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick,
                    cv2.LINE_AA)  # fmt: skip
    return out


def write_overlay(rgb: np.ndarray, cal: Calibration, path: str | Path) -> Path:
    """Draw the overlay on ``rgb`` (H, W, 3) uint8 and save it as an image file (format from
    the suffix); returns the path."""
    import cv2

    from worker.pipeline.faces import blur_faces

    path = Path(path)
    rgb, _ = blur_faces(rgb)  # every picture written has its faces blurred
    cv2.imwrite(str(path), cv2.cvtColor(draw_calibration(rgb, cal), cv2.COLOR_RGB2BGR))
    return path
