"""The ``device`` method: camera pitch and roll from the phone's own gravity sensor.

The capture page (``/visits/{id}/capture``) records the video and, through the recording, the
phone's gravity: ``DeviceMotionEvent.accelerationIncludingGravity`` or the ``GravitySensor``,
with the screen orientation angle at each sample. Both report, at rest, the reaction to
gravity, i.e. world "up", in the phone's own axes (W3C Device Orientation / Generic Sensor:
x to the right of the screen held in portrait, y to its top, z out of the screen towards the
user; a phone lying face up reads (0, 0, +9.81)).

The rear camera looks out of the back (device −z). With the screen turned by the orientation
angle θ (``screen.orientation.angle``: 90 = landscape with the phone's top to the left), the
video's frames are upright for that orientation, so in the camera's OpenCV axes (x right,
y down, z forward)::

    x_s = a_x cos θ − a_y sin θ,   y_s = a_x sin θ + a_y cos θ,   up_cam = (x_s, −y_s, −a_z)

and pitch and roll follow from ``normals.pitch_roll_from_up`` in the ``camera`` convention.
The phone must hold still: the longest steady stretch of samples is used, and the result is
trusted when it covers most of the recording and the pose is one a BBT camera uses.

Samples travel as a JSON sidecar next to the video (``sidecar_path``)::

    {"source": "devicemotion" | "gravitysensor", "samples": [[t_ms, ax, ay, az, angle], ...]}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.calibration.automatic import plausible
from worker.pipeline.calibration.normals import pitch_roll_from_up
from worker.pipeline.camera import Calibration
from worker.pipeline.errors import CalibrationError

SIDECAR_SUFFIX = ".gravity.json"
STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class DeviceParams:
    """Steadiness rules for the gravity samples.

    Attributes:
        steady_deg: a sample more than this far from its stretch's median direction is motion.
        magnitude_tol: a sample whose magnitude is further than this fraction from 1 g carries
            the hand's own acceleration, not gravity alone.
        min_samples: fewer usable samples than this: no result.
        min_steady_frac: the steady stretch must cover this fraction of the recording to be
            trusted.
    """

    steady_deg: float = 2.0
    magnitude_tol: float = 0.15
    min_samples: int = 5
    min_steady_frac: float = 0.6


def sidecar_path(video: str | Path) -> Path:
    """Where the gravity samples of ``video`` are stored: ``<video>.gravity.json``."""
    video = Path(video)
    return video.with_name(video.name + SIDECAR_SUFFIX)


def up_in_camera(samples: np.ndarray) -> np.ndarray:
    """Gravity readings -> unit world-up vectors in the rear camera's OpenCV axes.

    Args:
        samples: (N, 5) rows [t_ms, ax, ay, az, orientation angle deg] (m/s², device axes).

    Returns:
        (N, 3) unit vectors (rows of zeros where a reading is zero).
    """
    s = np.asarray(samples, float)
    if s.ndim != 2 or s.shape[1] != 5:
        raise ValueError(f"samples must be (N, 5), got {s.shape}")
    th = np.radians(s[:, 4])
    ax, ay, az = s[:, 1], s[:, 2], s[:, 3]
    xs = ax * np.cos(th) - ay * np.sin(th)
    ys = ax * np.sin(th) + ay * np.cos(th)
    up = np.stack([xs, -ys, -az], axis=1)
    norm = np.linalg.norm(up, axis=1, keepdims=True)
    return np.divide(up, norm, out=np.zeros_like(up), where=norm > 0)


def steady_stretch(up: np.ndarray, ok: np.ndarray, steady_deg: float) -> tuple[int, int]:
    """The longest run [i, j) of usable samples whose directions stay within ``steady_deg`` of
    the run's first usable sample's neighbourhood median (greedy, in time order).

    Args:
        up: (N, 3) unit vectors; ok: (N,) bool usable samples.

    Returns:
        (start, end) indices, end exclusive; (0, 0) when no sample is usable.
    """
    cos_tol = math.cos(math.radians(steady_deg))
    best, i, n = (0, 0), 0, len(up)
    while i < n:
        if not ok[i]:
            i += 1
            continue
        ref = up[i : min(n, i + 5)][ok[i : min(n, i + 5)]].mean(axis=0)
        ref /= np.linalg.norm(ref)
        j = i
        while j < n and (not ok[j] or float(up[j] @ ref) >= cos_tol):
            j += 1
        if j - i > best[1] - best[0]:
            best = (i, j)
        i = max(j, i + 1)
    return best


def read_sidecar(path: str | Path) -> dict[str, Any] | None:
    """The gravity sidecar as a dict, None when absent. Raises CalibrationError when broken."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CalibrationError("The phone's gravity samples could not be read.") from exc
    if not isinstance(data, dict):
        raise CalibrationError("The phone's gravity samples are not in the expected format.")
    return data


def gravity_calibration(
    samples: Any, source: str = "devicemotion", params: DeviceParams | None = None
) -> Calibration:
    """Pitch and roll from gravity samples (see the module docstring for the axes).

    Args:
        samples: (N, 5) rows [t_ms, ax, ay, az, orientation angle deg].
        source: which browser API gave them.
        params: steadiness rules.

    Returns:
        Calibration(method="device"), trusted when steady over most of the recording and
        plausible; ``details["reason"]`` says why (not).

    Raises:
        CalibrationError: too few usable samples.
    """
    params = params or DeviceParams()
    try:
        s = np.asarray(samples, float).reshape(-1, 5)
    except (TypeError, ValueError):
        raise CalibrationError(
            "The phone's gravity samples are not in the expected format."
        ) from None
    s = s[np.isfinite(s).all(axis=1)]
    if len(s) < params.min_samples:
        raise CalibrationError("The phone sent too few gravity samples to calibrate from.")
    s = s[np.argsort(s[:, 0], kind="stable")]
    up = up_in_camera(s)
    mag = np.linalg.norm(s[:, 1:4], axis=1) / STANDARD_GRAVITY
    ok = np.abs(mag - 1.0) <= params.magnitude_tol
    start, end = steady_stretch(up, ok, params.steady_deg)
    use = np.zeros(len(s), bool)
    use[start:end] = ok[start:end]
    if use.sum() < params.min_samples:
        raise CalibrationError("The phone never held still long enough to read its gravity.")
    mean = up[use].mean(axis=0)
    pitch, roll = pitch_roll_from_up(mean)
    t = s[:, 0] / 1000.0
    duration = max(float(t[-1] - t[0]), 1e-9)
    steady_s = float(t[end - 1] - t[start])
    frac = steady_s / duration if len(s) > 1 else 1.0
    spread = float(
        np.degrees(np.arccos(np.clip(up[use] @ (mean / np.linalg.norm(mean)), -1, 1))).max()
    )
    moved = start > 0 or end < len(s)
    problems = plausible(pitch, roll)
    if frac < params.min_steady_frac:
        problems.insert(0, f"the phone held still for only {frac:.0%} of the recording")
    confidence = round(float(np.clip(frac, 0.0, 1.0)) * (0.0 if problems else 1.0), 3)
    steady_note = (
        f"the phone moved during the recording; the steady part {t[start] - t[0]:.1f}–"
        f"{t[end - 1] - t[0]:.1f} s was used"
        if moved
        else "the phone held still throughout"
    )
    reason = (
        f"Applied: measured from the phone's gravity sensor ({steady_note})."
        if not problems
        else "Not applied: the phone's gravity is not trusted: " + "; ".join(problems) + "."
    )
    details = {
        "gravity_source": source,
        "samples": len(s),
        "samples_used": int(use.sum()),
        "steady_from_s": round(float(t[start] - t[0]), 2),
        "steady_to_s": round(float(t[end - 1] - t[0]), 2),
        "steady_fraction": round(frac, 3),
        "phone_moved": bool(moved),
        "spread_deg": round(spread, 2),
        "orientation_deg": float(np.median(s[use, 4])),
        "reason": reason,
    }
    return Calibration(pitch, roll, "device", confidence, details, trusted=not problems)


def device_calibration(video: str | Path, params: DeviceParams | None = None) -> Calibration | None:
    """The ``device`` calibration of a recording from its gravity sidecar; None when it has none
    (or the phone had no motion sensor).

    Raises:
        CalibrationError: the sidecar is unreadable or its samples unusable.
    """
    data = read_sidecar(sidecar_path(video))
    if data is None or not data.get("samples"):
        return None
    return gravity_calibration(data["samples"], str(data.get("source") or "devicemotion"), params)
