"""The camera convention every stage shares: axes, orientation, intrinsics, the calibration result.

Axes. Camera frame (OpenCV): x right, y down, z forward along the optical axis. World frame:
x right, y down along gravity, z horizontal forward; "up" is (0, -1, 0). A camera pitched
down by ``p`` degrees and rolled by ``r`` about its optical axis has orientation
``R = R_x(-p) @ R_z(r)``: world = R @ camera. Roll is positive when the camera turns clockwise
as seen from behind it (the scene then looks turned anticlockwise in the image).

Calibration (``worker.pipeline.calibration``) estimates (pitch, roll); kinematics applies them.
Both import this module, so neither goes through the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Old summaries have no ``trusted``: readers treat them as trusted when calibrated at or above
# this confidence (the rule before trust existed).
LOW_CONFIDENCE = 0.5

# A person's own statement of the camera (typed, clicked, a saved setup) is trusted once its
# method accepted it; the methods refuse implausible input rather than return it untrusted.
HUMAN_METHODS = frozenset({"given", "corners", "setup"})


@dataclass(frozen=True)
class Calibration:
    """Camera orientation used for gravity alignment.

    Attributes:
        pitch_deg: optical axis below horizontal; roll_deg: about the optical axis.
        method: "given", "uncalibrated", or a calibration method name.
        confidence: in [0, 1]; 0 when uncalibrated.
        details: JSON-serialisable evidence; ``details["reason"]`` says in plain words why the
            result is (not) trusted.
        trusted: whether the evidence says the estimate is right; only a trusted estimate is
            applied (``applies``). Left None, it is decided by the method: a person's statement
            (``HUMAN_METHODS``) with a pitch is trusted, anything else is not.
    """

    pitch_deg: float | None
    roll_deg: float = 0.0
    method: str = "uncalibrated"
    confidence: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)
    trusted: bool | None = None

    def __post_init__(self) -> None:
        if self.trusted is None:
            human = self.pitch_deg is not None and self.method in HUMAN_METHODS
            object.__setattr__(self, "trusted", human)


def applies(cal: Calibration) -> bool:
    """Whether ``cal`` is applied to the angles: it has a pitch and is trusted."""
    return cal.pitch_deg is not None and bool(cal.trusted)


def withheld(cal: Calibration) -> Calibration:
    """The uncalibrated stand-in for an estimate that is not applied.

    The estimate (pitch, roll and its overlay: the box outline and horizon it implies) moves
    into ``details["estimate"]``, so that nothing downstream can mistake it for the camera's
    orientation and the recording page draws nothing as "the box"; method, confidence and the
    reason stay for the page to explain.
    """
    if cal.pitch_deg is None and not cal.trusted:
        return cal
    overlay = ("box_corners_px", "horizon_px", "marker_corners_px")
    details = {k: v for k, v in cal.details.items() if k not in overlay}
    details["estimate"] = {
        "pitch_deg": None if cal.pitch_deg is None else round(float(cal.pitch_deg), 3),
        "roll_deg": round(float(cal.roll_deg), 3),
        **{k: cal.details[k] for k in overlay if k in cal.details},
    }
    return Calibration(None, 0.0, cal.method, cal.confidence, details, trusted=False)


DEFAULT_HFOV_DEG = 65.0  # a phone's main camera, when nothing better is known


def focal_from_hfov(width_px: float, hfov_deg: float = DEFAULT_HFOV_DEG) -> float:
    """Focal length (px) of a pinhole camera ``width_px`` wide with this horizontal view angle."""
    return (width_px / 2) / math.tan(math.radians(hfov_deg) / 2)


def intrinsics(focal_px: float, size: tuple[int, int]) -> np.ndarray:
    """(3, 3) pinhole matrix, principal point at the centre of an image of ``size`` (w, h)."""
    w, h = size
    return np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1.0]])


def camera_to_world(pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation taking camera-frame vectors to the gravity-aligned world frame.

    Args:
        pitch_deg: optical axis below the horizontal, degrees (positive = looking down).
        roll_deg: rotation about the optical axis, degrees (convention in the module docstring).

    Returns:
        (3, 3) rotation R with world = R @ camera.

    Example:
        >>> np.round(camera_to_world(30.0) @ [0, 0, 1], 3)  # optical axis points 30° down
        array([0.   , 0.5  , 0.866])
    """
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(-p), -np.sin(-p)], [0, np.sin(-p), np.cos(-p)]])
    rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return rx @ rz
