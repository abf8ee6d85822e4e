"""The analysis folder: what `bbt analyze` (and `bbt synth`) write, and how to read it back.

angles.csv      time_s, valid, then the 18 angles as <name>_deg (ANGLE_NAMES order)
keypoints.npz   camera-frame and gravity-aligned 3D keypoints, 2D keypoints, scores
summary.json    media facts, backend + versions, calibration, frame counts, per-angle
                median and range, warnings, what decoding found (damaged ranges, where the
                frames end); "synthetic": true for generated data. Strict JSON: a value that
                is not a finite number is null, never NaN or Infinity
overlays/       a few PNG frames with skeleton and hand drawn, faces blurred (summary.json:
                faces_blurred, faces.regions); angles.png, the time series
movement.json   transfer cycles, phases, block count, smoothness (``worker.pipeline.movement``)
calibration_frame.jpg   the frame the calibration used, at the recording's own size (clicked
                box corners are in its pixels), faces blurred
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from worker.pipeline.camera import Calibration
from worker.pipeline.faces import Box, FaceBlurParams, blur_faces, faces_summary
from worker.pipeline.kinematics import ANGLE_NAMES, Angles, KinematicsParams
from worker.pipeline.pose.base import BODY_JOINTS, HAND_JOINTS, PoseSequence

if TYPE_CHECKING:
    from worker.pipeline.analysis import Analysis

SCHEMA = "bbt-analysis/1"
ANGLES_CSV = "angles.csv"
KEYPOINTS_NPZ = "keypoints.npz"
SUMMARY_JSON = "summary.json"
CALIBRATION_FRAME = "calibration_frame.jpg"
CSV_COLUMNS = ("time_s", "valid", *(f"{n}_deg" for n in ANGLE_NAMES))


def write_angles_csv(path: Path, angles: Angles) -> None:
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(CSV_COLUMNS)
        for t, ok, row in zip(angles.times_s, angles.valid, angles.values, strict=True):
            out.writerow(
                [f"{t:.4f}", int(bool(ok)), *("" if np.isnan(v) else f"{v:.3f}" for v in row)]
            )


def write_keypoints(path: Path, pose: PoseSequence, angles: Angles) -> None:
    np.savez_compressed(
        path,
        times_s=pose.times_s,
        valid=angles.valid,
        body_joints=np.array(BODY_JOINTS),
        hand_joints=np.array(HAND_JOINTS),
        body_camera=pose.body_world,
        body_image=pose.body_image,
        body_visibility=pose.body_visibility,
        hand_camera=pose.hand_world,
        hand_image=pose.hand_image,
        hand_score=pose.hand_score,
        notes=np.array(pose.notes, dtype=str),
        body_world=angles.world_body,
        hand_world=angles.world_hand,
        pitch_deg=angles.pitch_deg,
        roll_deg=angles.roll_deg,
    )


def angle_stats(angles: Angles) -> dict[str, dict[str, float | None]]:
    """Per-angle median, min and max over valid frames (None when no frame is valid)."""
    out: dict[str, dict[str, float | None]] = {}
    ok = angles.values[angles.valid]
    for i, name in enumerate(ANGLE_NAMES):
        col = ok[:, i] if len(ok) else np.array([])
        out[name] = (
            {"median": round(float(np.median(col)), 2), "min": round(float(col.min()), 2),
             "max": round(float(col.max()), 2)}
            if len(col) else {"median": None, "min": None, "max": None}
        )  # fmt: skip
    return out


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    text = json.dumps({"schema": SCHEMA, **finite_json(summary)}, indent=2, allow_nan=False)
    path.write_text(text)


def finite_json(value: Any) -> Any:
    """``value`` as strict JSON data: NaN and ±inf become None, numpy scalars and arrays plain
    numbers and lists, tuples lists (for summary.json and for JSON columns, which PostgreSQL
    refuses NaN in).

    Example: ``finite_json({"d": float("nan"), "xs": (1.0, np.inf)}) == {"d": None,
    "xs": [1.0, None]}``.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    if value is None or isinstance(value, str | int | bool):
        return value
    raise TypeError(f"cannot serialise {type(value).__name__}")


@dataclass(frozen=True)
class AngleTable:
    """angles.csv read back.

    Attributes:
        times_s: (T,); values: (T, 18) degrees, NaN where empty; valid: (T,) bool.
    """

    times_s: np.ndarray
    values: np.ndarray
    valid: np.ndarray


def read_angles(folder: str | Path) -> AngleTable:
    """Read an analysis folder's angles.csv; refuses a file with other columns."""
    path = Path(folder) / ANGLES_CSV
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        raise ValueError(f"{path} is not a BBT Vision angles file (unexpected header)")
    body = rows[1:]
    times = np.array([float(r[0]) for r in body])
    valid = np.array([r[1] == "1" for r in body], dtype=bool)
    values = np.array(
        [[float(x) if x else np.nan for x in r[2:]] for r in body], dtype=float
    ).reshape(len(body), len(ANGLE_NAMES))
    return AngleTable(times, values, valid)


def read_summary(folder: str | Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((Path(folder) / SUMMARY_JSON).read_text())
    return data


def write_analysis(
    result: Analysis,
    out_dir: str | Path,
    extra: dict[str, Any] | None = None,
    faces_params: FaceBlurParams | None = None,
) -> Path:
    """Write an ``analysis.Analysis`` as an analysis folder; returns the folder.

    ``extra`` is merged into summary.json (e.g. {"synthetic": true}); ``faces_params`` sets how
    faces are blurred in the pictures (default: on).
    """
    from worker.pipeline import movement, render

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    angles: Angles = result.angles
    write_angles_csv(out / ANGLES_CSV, angles)
    write_keypoints(out / KEYPOINTS_NPZ, result.pose, angles)
    written = render.write_overlays(
        out / "overlays", result.previews, result.pose, angles.valid, faces_params=faces_params
    )
    overlays = [name for name, _ in written]
    render.plot_angles(out / "angles.png", angles)
    summary: dict[str, Any] = {
        "synthetic": False,
        "media": result.info.as_dict(),
        "hand": result.pose.hand,
        "backend": {"name": result.pose.backend, "version": result.backend_version},
        "versions": _versions(),
        "calibration": _calibration_block(result.calibration, angles),
        "frames": _frames_block(angles),
        "angles": angle_stats(angles),
        "filtering": _filtering_block(angles),
        "overlays": [f"overlays/{n}" for n in overlays],
        **faces_summary(faces_params, {f"overlays/{n}": k for n, k in written}),
        "warnings": list(result.warnings),
        "decoding": result.decoding.as_dict() if result.decoding else None,
        **(extra or {}),
    }
    write_summary(out / SUMMARY_JSON, summary)
    movement.write_safely(out, result.pose, angles, result.calibration.details)
    return out


def _calibration_block(cal: Calibration, angles: Angles) -> dict[str, Any]:
    """summary.json's calibration: what was applied, plus ``trusted``, ``applied`` and a
    plain-language ``reason`` (CONTRACT: reference builds and the pages read these three)."""
    applied = bool(angles.calibrated)
    reason = cal.details.get("reason") or (
        f"Applied: {cal.method} calibration." if applied else "Not applied: no calibration."
    )
    return {
        "pitch_deg": cal.pitch_deg,
        # No pitch, no orientation: a roll of 0.0 beside a null pitch would read as measured.
        "roll_deg": cal.roll_deg if cal.pitch_deg is not None else None,
        "method": cal.method,
        "confidence": cal.confidence,
        "calibrated": applied,
        **cal.details,
        "trusted": bool(cal.trusted),
        "applied": applied,
        "reason": reason,
    }


def calibration_applied(summary: Mapping[str, Any]) -> bool:
    """Whether the calibration in summary.json (``_calibration_block``) was applied to the
    angles; summaries from before ``applied`` existed say ``calibrated``."""
    cal = summary.get("calibration") or {}
    return bool(cal.get("applied", cal.get("calibrated", False)))


def _filtering_block(angles: Angles) -> dict[str, Any]:
    """summary.json "filtering": the filter settings (``filtering.FilterParams``), "noise_deg"
    {angle: degrees} (robust SD of raw − filtered on valid frames), "doubtful_frames" (a
    finger's 3D contradicted the 2D) and "not_measured_frames" (interpolated by the pose stage).
    """
    return dict(angles.filtering)


def _frames_block(angles: Angles) -> dict[str, Any]:
    n = len(angles.valid)
    return {
        "total": n,
        "valid": int(angles.valid.sum()),
        "valid_fraction": round(float(angles.valid.mean()), 4) if n else 0.0,
        "fps": float(1.0 / np.median(np.diff(angles.times_s))) if n > 1 else None,
    }


def work_dir(out: str | Path) -> Path:
    """The private folder beside ``out`` that this thread writes an analysis into before
    swapping it in whole (``<name>.tmp-<pid>-<thread>``)."""
    out = Path(out)
    return out.with_name(f"{out.name}.tmp-{os.getpid()}-{threading.get_ident()}")


def work_dirs(out: str | Path) -> list[Path]:
    """The folders beside ``out`` that belong to it: work folders of analyses (``<name>.tmp-*``)
    and of re-calibrations (``<name>.recal-*``, ``<name>.old-*``), left behind when the process
    writing them was killed."""
    out = Path(out)
    if not out.parent.is_dir():
        return []
    return sorted(p for p in out.parent.glob(f"{out.name}.*") if p.is_dir())


def remove_analysis(out: str | Path) -> None:
    """Delete an analysis folder and every work folder of it (``work_dirs``)."""
    for folder in [Path(out), *work_dirs(out)]:
        shutil.rmtree(folder, ignore_errors=True)


def write_calibration_frame(
    rgb: np.ndarray,
    folder: str | Path,
    faces_params: FaceBlurParams | None = None,
    extra_regions: Sequence[Box] = (),
) -> Path:
    """Save the calibration frame (H, W, 3) RGB uint8 as a JPEG at its own size, faces blurred
    (``faces.blur_faces``; ``extra_regions`` e.g. the patient's ``faces.head_box``, in its
    pixels). When the folder has a summary.json, its ``faces.regions`` gets this image's count.
    """
    import cv2

    rgb, regions = blur_faces(rgb, extra_regions, faces_params)
    out = Path(folder) / CALIBRATION_FRAME
    tmp = out.with_suffix(".tmp.jpg")
    cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
    os.replace(tmp, out)
    if (out.parent / SUMMARY_JSON).is_file() and (faces_params or FaceBlurParams()).enabled:
        summary = read_summary(out.parent)
        summary.pop("schema", None)
        summary.setdefault("faces", {}).setdefault("regions", {})[CALIBRATION_FRAME] = len(regions)
        write_summary(out.parent / SUMMARY_JSON, summary)
    return out


def read_pose(folder: str | Path) -> PoseSequence:
    """The camera-frame poses stored in an analysis folder's keypoints.npz."""
    folder = Path(folder)
    summary = read_summary(folder)
    with np.load(folder / KEYPOINTS_NPZ) as kp:
        n = len(kp["times_s"])
        return PoseSequence(
            times_s=kp["times_s"],
            body_world=kp["body_camera"],
            body_image=kp["body_image"],
            body_visibility=kp["body_visibility"],
            hand_world=kp["hand_camera"],
            hand_image=kp["hand_image"],
            hand_score=kp["hand_score"],
            notes=tuple(str(x) for x in kp["notes"]) if "notes" in kp else ("",) * n,
            hand=summary["hand"],
            backend=summary.get("backend", {}).get("name", "unknown"),
            image_size=(int(summary["media"]["width"]), int(summary["media"]["height"])),
        )


def recalibrate(
    folder: str | Path, calibration: Calibration, params: KinematicsParams | None = None
) -> Angles:
    """Apply a new calibration to an analysed recording without re-running pose.

    Only the gravity alignment changes (so only the trunk angle and the world keypoints):
    angles.csv, keypoints.npz, angles.png and summary.json's calibration, angle statistics and
    warnings are rewritten; media facts, overlays and the frame masks stay as they were.

    Args:
        folder: an analysis folder written by ``write_analysis``.
        calibration: the new calibration (e.g. from clicked box corners); applied only when
            trusted (``camera.applies``), else the recording becomes uncalibrated.
        params: tracking thresholds; defaults when None.
    """
    from worker.pipeline import render
    from worker.pipeline.camera import applies, withheld
    from worker.pipeline.kinematics import compute_angles
    from worker.pipeline.result_warnings import (
        LOW_CONFIDENCE_WARNING,
        UNCALIBRATED,
        calibration_warning,
    )

    folder = Path(folder)
    pose = read_pose(folder)
    if not applies(calibration):
        calibration = withheld(calibration)  # an untrusted estimate is never applied
    angles = compute_angles(pose, calibration.pitch_deg, calibration.roll_deg, params)
    write_angles_csv(folder / ANGLES_CSV, angles)
    write_keypoints(folder / KEYPOINTS_NPZ, pose, angles)
    render.plot_angles(folder / "angles.png", angles)
    summary = read_summary(folder)
    summary.pop("schema", None)
    summary["calibration"] = _calibration_block(calibration, angles)
    summary["frames"] = _frames_block(angles)
    summary["angles"] = angle_stats(angles)
    # Only the calibration warning changes; the others (tracking, synthetic...) stay.
    kept = [
        w
        for w in summary.get("warnings", [])
        if not w.startswith((UNCALIBRATED, LOW_CONFIDENCE_WARNING))
    ]
    new = calibration_warning(angles, calibration)
    summary["warnings"] = ([new] if new else []) + kept
    write_summary(folder / SUMMARY_JSON, summary)
    return angles


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("bbt-vision", "mediapipe", "numpy", "opencv-python-headless", "av"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out
