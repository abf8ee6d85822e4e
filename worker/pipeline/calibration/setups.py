"""Saved camera setups: one calibration reused for later recordings from the same camera placement.

A clinic that films every test from a fixed tripod calibrates once (by marker, by clicking the
box corners, or automatically) and stores the result under a name. A later recording from that
setup takes the stored pitch and roll; the frame size is checked so that a setup made in
landscape is not applied to a portrait recording. Storage here is a small JSON file; the web app
keeps the same fields in its database (its ORM row is ``app.models.CameraSetup``; this is the
pipeline's value, ``SavedSetup``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from worker.pipeline.calibration.automatic import AUTO_TRUST_CONFIDENCE
from worker.pipeline.calibration.overlay import horizon_line
from worker.pipeline.camera import Calibration, focal_from_hfov
from worker.pipeline.errors import CalibrationError


@dataclass(frozen=True)
class SavedSetup:
    """A named, stored camera orientation.

    Attributes:
        name: what the therapist calls it ("Room 2 tripod").
        pitch_deg, roll_deg: the calibration (``camera`` convention).
        method: how it was measured ("corners", "marker", "auto").
        confidence: that calibration's confidence.
        image_size: (width, height) of the frames it was measured on, or None.
        focal_px: focal length used, if known.
        source: the recording or file it was measured on.
        created: ISO 8601 UTC time.
    """

    name: str
    pitch_deg: float
    roll_deg: float
    method: str
    confidence: float
    image_size: tuple[int, int] | None = None
    focal_px: float | None = None
    source: str = ""
    created: str = ""


def setup_from_calibration(name: str, cal: Calibration, source: str = "") -> SavedSetup:
    """Turn a calibration into a named setup. Raises CalibrationError for an uncalibrated one."""
    if cal.pitch_deg is None or not cal.trusted:
        raise CalibrationError(
            "Only a trusted calibration can be saved as a camera setup (this one is "
            + ("uncalibrated)." if cal.pitch_deg is None else "not trusted).")
        )
    size = cal.details.get("image_size")
    focal = cal.details.get("focal_px")
    return SavedSetup(
        name=name,
        pitch_deg=float(cal.pitch_deg),
        roll_deg=float(cal.roll_deg),
        method=cal.method,
        confidence=float(cal.confidence),
        image_size=(int(size[0]), int(size[1])) if size else None,
        focal_px=float(focal) if focal is not None else None,
        source=source,
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )


def setup_to_calibration(setup: SavedSetup, size: tuple[int, int] | None = None) -> Calibration:
    """The stored calibration for a recording of frame ``size`` (w, h), checked against it.

    Raises:
        CalibrationError: the recording's orientation (portrait/landscape) or aspect ratio differs
            from the setup's, so it cannot be the same camera placement.
    """
    if size is not None and setup.image_size is not None:
        (w0, h0), (w, h) = setup.image_size, size
        if abs(w0 / h0 - w / h) > 0.02 * (w0 / h0):
            raise CalibrationError(
                f"The camera setup {setup.name!r} was measured on {w0}×{h0} frames but this "
                f"recording is {w}×{h}; it is not the same camera placement. Calibrate again."
            )
    # A setup is a person's choice of a stored measurement; one measured automatically is
    # trusted only as far as that measurement was (setups saved before trust existed).
    trusted = setup.method != "auto" or setup.confidence >= AUTO_TRUST_CONFIDENCE
    reason = (
        f"Applied: the saved camera setup {setup.name!r}."
        if trusted
        else f"Not applied: the saved camera setup {setup.name!r} was measured automatically "
        f"with a confidence of {setup.confidence:.2f}, too low to trust."
    )
    details: dict[str, Any] = {"setup": setup.name, "setup_method": setup.method,
                               "setup_created": setup.created, "reason": reason}  # fmt: skip
    size = size or setup.image_size
    if size is not None:
        # The horizon for the page's overlay, with the setup's focal length scaled to this frame.
        w, h = int(size[0]), int(size[1])
        focal = focal_from_hfov(w)
        if setup.focal_px and setup.image_size:
            focal = float(setup.focal_px) * w / float(setup.image_size[0])
        horizon = horizon_line(setup.pitch_deg, setup.roll_deg, focal, (w, h))
        details |= {"image_size": [w, h], "focal_px": round(focal, 1), "horizon_px": horizon}
    return Calibration(
        setup.pitch_deg, setup.roll_deg, "setup", setup.confidence, details, trusted=trusted
    )


def save_setup(setup: SavedSetup, path: str | Path) -> Path:
    """Write ``setup`` as JSON to ``path``; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(asdict(setup), indent=2) + "\n", encoding="utf-8")
    return path


def load_setup(path: str | Path) -> SavedSetup:
    """Read a setup written by ``save_setup``. Raises CalibrationError when unreadable."""
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
        size = raw.get("image_size")
        raw["image_size"] = tuple(size) if size else None
        return SavedSetup(**raw)
    except (OSError, ValueError, TypeError) as exc:
        raise CalibrationError(
            f"The camera setup file {Path(path).name} could not be read."
        ) from exc
