"""Draw a calibration over its frame so that a therapist can check it at a glance.

The box outline (the fitted or clicked top rim) and the horizon come from
``Calibration.details`` (image pixels); a wrong pitch shows as an outline off the box's rim and
a horizon that is not level with the room.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from worker.pipeline.analysis import Calibration

OUTLINE_RGB = (0, 220, 255)
HORIZON_RGB = (255, 200, 0)


def draw_overlay(rgb: np.ndarray, cal: Calibration) -> np.ndarray:
    """A copy of ``rgb`` (H, W, 3) uint8 with the box outline, the horizon and a caption.

    Coordinates in ``cal.details`` refer to ``details["image_size"]``; they are scaled when the
    frame has another size (e.g. a preview).
    """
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
    """Draw the overlay and save it as an image file (format from the suffix)."""
    path = Path(path)
    cv2.imwrite(str(path), cv2.cvtColor(draw_overlay(rgb, cal), cv2.COLOR_RGB2BGR))
    return path
