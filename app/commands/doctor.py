"""``bbt doctor --backend sam3d_body|segman|sam3d_objects [--image FILE]``: check a GPU backend.

Loads the model exactly as the worker would (same settings, same adapter), runs one frame
through it and prints what it found: the upstream checkout and whether it is the pinned commit,
the environment (Python, torch, GPU), the weights, load and frame times and the result. Without
``--image`` the frame is a synthetic grey 1280×720 picture (it proves the model runs; use a
recording's frame to see a real result). A missing piece ends with ``error: ...`` and status 2,
like every other command. README "GPU backends" shows the expected output.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from app.config import Settings, get_settings

Say = Callable[[str, object], None]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check a GPU backend: load its model, run one frame")
    p.add_argument("--backend", required=True, choices=list(CHECKS))
    p.add_argument("--image", type=Path, default=None,
                   help="an image or a recording (first frame); default: synthetic")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rgb, what = _frame(args.image)

    def say(key: str, value: object) -> None:
        print(f"{key:<9} {value}", flush=True)

    say("backend", args.backend)
    CHECKS[args.backend](get_settings(), rgb, what, say)
    say("result", "ok")
    return 0


def _frame(path: Path | None) -> tuple[np.ndarray, str]:
    if path is None:
        return np.full((720, 1280, 3), 128, np.uint8), "synthetic grey frame"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    from worker.pipeline import decode, video
    from worker.pipeline.calibration import IMAGE_SUFFIXES, read_image

    if path.suffix.lower() in IMAGE_SUFFIXES:
        return read_image(path)[0][1], path.name
    info = video.probe(path, video.VideoParams(min_duration_s=0.0))
    frame = next(decode.iter_frames(path, info, stop_index=1))
    return frame.rgb, f"{path.name}, first frame"


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _environment(info: dict[str, Any]) -> str:
    parts = [f"Python {info.get('python', '?')}"]
    if info.get("torch"):
        parts.append(f"torch {info['torch']} (CUDA {info.get('torch_cuda')})")
    for key in ("mmseg", "mmcv"):
        if info.get(key):
            parts.append(f"{key} {info[key]}")
    parts.append(f"GPU {info.get('gpu', '?')} as {info.get('device')}")
    if info.get("cuda_visible_devices"):
        parts.append(f"CUDA_VISIBLE_DEVICES={info['cuda_visible_devices']}")
    return ", ".join(parts)


def _sam3d_body(s: Settings, rgb: np.ndarray, what: str, say: Say) -> None:
    import sys

    from worker.pipeline.pose.base import BODY_INDEX, create_estimator

    options = dict(s.model_copy(update={"pose_backend": "sam3d_body"}).pose_backend_options())
    say("weights", f"{options.get('checkpoint_path')} + {options.get('mhr_path')}")
    est, load_s = _timed(lambda: create_estimator("sam3d_body", **options))
    torch = sys.modules.get("torch")
    gpu = torch.cuda.get_device_name(0) if torch is not None else "?"
    say("upstream", est.upstream.get("checkout"))
    say("python", f"{sys.version.split()[0]}, torch {getattr(torch, '__version__', '?')}, "
                  f"GPU {gpu} ({est.upstream.get('device')})")  # fmt: skip
    say("detector", est.upstream.get("detector"))
    say("load", f"{load_s:.1f} s")
    frame, frame_s = _timed(lambda: est.estimate(rgb, "right"))
    h, w = rgb.shape[:2]
    if frame.note:
        found = frame.note
    else:
        x, y = frame.body_image[BODY_INDEX["right_wrist"]]
        found = f"patient found, right wrist at ({x:.0f}, {y:.0f}) px"
    say("frame", f"{w}x{h} ({what}) in {frame_s:.2f} s: {found}")
    say("focal", f"cam_int {est.camera['focal_px']:.1f} px ({est.camera['source']})")
    say("version", est.version)


def _segman(s: Settings, rgb: np.ndarray, what: str, say: Say) -> None:
    from worker.pipeline.calibration.backends.runner import commit_note
    from worker.pipeline.calibration.backends.segman import UPSTREAM_COMMIT, SegmanSegmenter

    say("weights", f"{s.segman_config} + {s.segman_checkpoint}")
    seg, load_s = _timed(lambda: SegmanSegmenter(
        s.segman_config, s.segman_checkpoint, python=s.segman_python, repo_path=s.segman_repo,
        device=s.gpu_device,
    ))  # fmt: skip
    say("upstream", commit_note(s.segman_repo, UPSTREAM_COMMIT))
    say("python", f"{s.segman_python}: {_environment(seg.info)}")
    say("load", f"{load_s:.1f} s")
    mask, frame_s = _timed(lambda: seg.segment(rgb))
    h, w = rgb.shape[:2]
    shares = ", ".join(f"{name} {np.mean(mask == k):.1%}"
                       for k, name in enumerate(("background", "front", "rest")))  # fmt: skip
    say("frame", f"{w}x{h} ({what}) in {frame_s:.2f} s: mask {shares}")


def _sam3d_objects(s: Settings, rgb: np.ndarray, what: str, say: Say) -> None:
    from worker.pipeline.calibration.backends.runner import commit_note
    from worker.pipeline.calibration.backends.sam3d_objects import (
        UPSTREAM_COMMIT,
        Sam3dObjectsPointMap,
    )

    say("weights", s.sam3d_objects_config)
    source, load_s = _timed(lambda: Sam3dObjectsPointMap(
        s.sam3d_objects_config, repo_path=s.sam3d_objects_repo,
        python=s.sam3d_objects_python, device=s.gpu_device,
    ))  # fmt: skip
    say("upstream", commit_note(s.sam3d_objects_repo, UPSTREAM_COMMIT))
    say("python", f"{s.sam3d_objects_python}: {_environment(source.info)}")
    say("load", f"{load_s:.1f} s")
    h, w = rgb.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    mask[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3] = 1  # a centred "front face"
    pm, frame_s = _timed(lambda: source.point_map(rgb, mask))
    returned = "x".join(str(n) for n in pm.details.get("point_map_returned_shape", []))
    finite = np.isfinite(pm.points).all(axis=-1)
    z = pm.points[..., 2][finite & pm.front]
    depth = f"median depth {np.median(z):.2f} on the centre" if z.size else "no depth"
    say("frame", f"{w}x{h} ({what}) in {frame_s:.2f} s: point map {pm.points.shape[1]}x"
                 f"{pm.points.shape[0]} (returned {returned}), {finite.mean():.1%} finite, "
                 f"{depth}")  # fmt: skip


CHECKS: dict[str, Callable[[Settings, np.ndarray, str, Say], None]] = {
    "sam3d_body": _sam3d_body,
    "segman": _segman,
    "sam3d_objects": _sam3d_objects,
}
