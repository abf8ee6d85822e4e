"""``bbt calibrate VIDEO_OR_IMAGE [--method auto|marker|corners|setup] [--corners x1,y1,...]``.

Prints one JSON object: pitch_deg, roll_deg, confidence, trusted (only a trusted estimate is
applied to a recording's angles), reason, method, best_frame and the overlay details (box
outline, horizon) in image pixels. ``--save-setup FILE --name NAME`` also stores the
result as a camera setup; ``--method setup --setup FILE`` reuses one for another recording.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from worker.pipeline.camera import Calibration


def _corners(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            "corners must be numbers: x1,y1,x2,y2,x3,y3,x4,y4"
        ) from None
    if len(values) != 8:
        raise argparse.ArgumentTypeError(
            f"corners needs 8 numbers (4 x,y pairs), got {len(values)}"
        )
    return values


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="camera pitch and roll from the BBT box")
    p.add_argument("source", type=Path, help="a recording or a still image")
    p.add_argument("--method", default="auto", choices=("auto", "marker", "corners", "setup"))
    p.add_argument("--corners", type=_corners, default=None,
                   help="top-rim corners x1,y1,...,x4,y4 in pixels (--method corners)")  # fmt: skip
    p.add_argument("--frame", type=int, default=None,
                   help="frame (22 fps timeline) the corners were clicked on")  # fmt: skip
    p.add_argument("--focal", type=float, default=None, help="focal length in pixels, if known")
    p.add_argument("--marker-id", type=int, default=None, help="ArUco id (default: any)")
    p.add_argument("--marker-dict", default="DICT_ARUCO_MIP_36h12", help="cv2.aruco dictionary")
    p.add_argument("--marker-on", default="table", choices=("table", "front"),
                   help="where the marker lies")  # fmt: skip
    p.add_argument("--setup", type=Path, default=None, help="camera setup file (--method setup)")
    p.add_argument("--save-setup", type=Path, default=None, help="also save as a camera setup")
    p.add_argument("--name", default=None, help="name of the saved setup (default: file stem)")
    p.add_argument("--overlay", type=Path, default=None,
                   help="write the best frame with box outline and horizon")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from worker.pipeline.calibration import CalibrationParams, calibrate_video

    if not args.source.is_file():
        raise FileNotFoundError(f"{args.source} does not exist")
    options: dict[str, Any] = {
        "corners": {"corners": args.corners},
        "marker": {"marker_id": args.marker_id, "dictionary": args.marker_dict,
                   "placement": args.marker_on},
        "setup": {"setup": args.setup},
        "auto": {},
    }[args.method]  # fmt: skip
    params = CalibrationParams(focal_px=args.focal)
    cal = calibrate_video(args.source, method=args.method, params=params, frame_index=args.frame,
                          **options)  # fmt: skip
    out = {
        "pitch_deg": None if cal.pitch_deg is None else round(cal.pitch_deg, 3),
        "roll_deg": round(cal.roll_deg, 3),
        "confidence": cal.confidence,
        "trusted": bool(cal.trusted),
        "reason": cal.details.get("reason"),
        "method": cal.method,
        "best_frame": cal.details.get("best_frame"),
        "details": cal.details,
    }
    if args.overlay is not None:
        out["overlay"] = str(_write_overlay(args.source, cal, args.overlay))
    if args.save_setup is not None:
        from worker.pipeline.calibration.setups import save_setup, setup_from_calibration

        name = args.name or args.save_setup.stem
        save_setup(setup_from_calibration(name, cal, str(args.source)), args.save_setup)
        out["saved_setup"] = str(args.save_setup)
    print(json.dumps(out))
    return 0


def _write_overlay(source: Path, cal: Calibration, path: Path) -> Path:
    from worker.pipeline import decode, video
    from worker.pipeline.calibration import IMAGE_SUFFIXES, read_image
    from worker.pipeline.calibration.overlay import write_overlay

    if source.suffix.lower() in IMAGE_SUFFIXES:
        rgb = read_image(source)[0][1]
    else:
        info = video.probe(source, video.VideoParams(min_duration_s=0.0))
        k = int(cal.details.get("best_frame") or 0)
        frame = next(decode.iter_frames(source, info, start_index=k, stop_index=k + 1), None)
        if frame is None:
            frame = next(decode.iter_frames(source, info, stop_index=1))
        rgb = frame.rgb
    return write_overlay(rgb, cal, path)
