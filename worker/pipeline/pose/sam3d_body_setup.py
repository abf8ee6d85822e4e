"""Finding and loading SAM 3D Body's upstream checkout, weights and GPU for the adapter in
``worker.pipeline.pose.sam3d_body`` (the PYTHONPATH route, the detector file, the device rule).
"""

from __future__ import annotations

import importlib
import logging
import os
from pathlib import Path
from typing import Any

from worker.pipeline.calibration.backends.runner import (
    commit_note,
    git_commit,
    gpu_index,
    visible_devices,
    worker_visible_devices,
)
from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

UPSTREAM = "facebookresearch/sam-3d-body"
UPSTREAM_COMMIT = "b5c765a0d89d789985e186d396315e7590887b94"
DETECTOR_FILE = "model_final_f05665.pkl"  # ViTDet-H, COCO cascade Mask R-CNN (detectron2 zoo)
DETECTOR_CONFIG = "cascade_mask_rcnn_vitdet_h_75ep.py"  # in upstream's tools/


def find_upstream() -> Path:
    """The sam-3d-body checkout on the path: ``sam_3d_body`` and ``tools`` from one folder.

    Raises:
        BackendUnavailableError: not importable, or ``tools`` comes from somewhere else.
    """
    try:
        package = importlib.import_module("sam_3d_body")
    except ImportError as exc:
        raise BackendUnavailableError(
            "SAM 3D Body is not installed (Python package 'sam_3d_body' not importable). Its "
            "repository has no setup.py, so `pip install -e .` does not work: clone "
            f"{UPSTREAM} at {UPSTREAM_COMMIT[:12]} and put the checkout on the worker's "
            "PYTHONPATH (README, 'GPU backends'), or choose the 'mediapipe' backend. "
            f"({exc})"
        ) from exc
    root = Path(str(package.__file__)).resolve().parent.parent
    try:
        detector_module = importlib.import_module("tools.build_detector")
    except ImportError as exc:
        raise BackendUnavailableError(
            f"SAM 3D Body's detector (tools/build_detector.py) is not importable, though "
            f"sam_3d_body was found in {root}: put that checkout itself on PYTHONPATH (not "
            "only its package), or set detector=None."
        ) from exc
    tools_root = Path(str(detector_module.__file__)).resolve().parent.parent
    if tools_root != root:
        raise BackendUnavailableError(
            f"'tools.build_detector' was imported from {tools_root}, but sam_3d_body from "
            f"{root}: another 'tools' package shadows upstream's; put {root} first on "
            "PYTHONPATH."
        )
    return root


def _detector_folder(detector: str, detector_path: str | Path | None, root: Path) -> Path:
    """The folder to hand to upstream's HumanDetector, after checking its files exist."""
    path = Path(detector_path) if detector_path else None
    if path is not None and path.is_file() and path.name == DETECTOR_FILE:
        path = path.parent
    if path is None or not (path / DETECTOR_FILE).is_file():
        raise BackendUnavailableError(
            f"SAM 3D Body detector {detector!r}: {DETECTOR_FILE} not found in "
            f"{str(detector_path or '(detector_path not set)')!r} (upstream would fail inside "
            "detectron2 with an AssertionError). Download ViTDet-H's weights from detectron2's "
            f"model zoo into that folder (BBT_SAM3D_BODY_DETECTOR_PATH), or set detector=None "
            "to treat the whole frame as the patient."
        )
    if not (root / "tools" / DETECTOR_CONFIG).is_file():
        raise BackendUnavailableError(
            f"SAM 3D Body's detector config tools/{DETECTOR_CONFIG} is missing from {root}: "
            f"check out {UPSTREAM} at {UPSTREAM_COMMIT[:12]}."
        )
    return path


def _cuda_device(device: str, torch: Any) -> str:
    """Apply the device rule; returns the device string upstream gets ("cuda")."""
    index = gpu_index(device, "SAM 3D Body")
    visible = visible_devices(index, worker_visible_devices())
    if visible is not None:
        if torch.cuda.is_initialized():
            raise BackendUnavailableError(
                f"SAM 3D Body moves every batch to 'cuda' (GPU 0), so {device!r} needs "
                f"CUDA_VISIBLE_DEVICES={visible} before CUDA starts; CUDA is already in use in "
                f"this process: set CUDA_VISIBLE_DEVICES={visible} and BBT_GPU_DEVICE=cuda for "
                "the worker instead."
            )
        os.environ["CUDA_VISIBLE_DEVICES"] = visible
        log.info("SAM 3D Body: %s -> CUDA_VISIBLE_DEVICES=%s, device 'cuda'", device, visible)
    if not torch.cuda.is_available():
        raise BackendUnavailableError(
            "SAM 3D Body needs a CUDA GPU and none is available here (torch "
            f"{getattr(torch, '__version__', '?')}): run it on the GPU worker, or choose "
            "'mediapipe'."
        )
    return "cuda"


def load_upstream(
    checkpoint_path: str | Path | None,
    mhr_path: str | Path | None,
    device: str,
    detector: str | None,
    detector_path: str | Path | None,
) -> tuple[Any, str, dict[str, Any]]:
    """Build the upstream estimator, or raise BackendUnavailableError saying what to fix."""
    gpu_index(device, "SAM 3D Body")  # refuse "cpu" & co. before importing anything
    root = find_upstream()
    for what, path, hint in (
        ("checkpoint", checkpoint_path, "model.ckpt of facebook/sam-3d-body-dinov3"),
        ("MHR model", mhr_path, "assets/mhr_model.pt beside the checkpoint"),
    ):
        if not path or not Path(path).is_file():
            raise BackendUnavailableError(
                f"SAM 3D Body {what} file not found at {str(path or '(not set)')!r}: download "
                f"it ({hint}) and set its path in the settings."
            )
    folder = _detector_folder(detector, detector_path, root) if detector else None
    import torch

    upstream_device = _cuda_device(device, torch)
    package = importlib.import_module("sam_3d_body")
    log.info("loading SAM 3D Body from %s on %s (%s)", checkpoint_path, device, root)
    model, model_cfg = package.load_sam_3d_body(
        str(checkpoint_path), device=upstream_device, mhr_path=str(mhr_path)
    )
    human_detector = None
    if detector:
        detector_module = importlib.import_module("tools.build_detector")
        human_detector = detector_module.HumanDetector(
            name=detector, device=upstream_device, path=str(folder)
        )
    estimator = package.SAM3DBodyEstimator(
        sam_3d_body_model=model, model_cfg=model_cfg, human_detector=human_detector
    )
    commit = git_commit(root)
    tag = commit[:7] if commit else str(getattr(package, "__version__", "?"))
    version = f"sam_3d_body {tag} {Path(str(checkpoint_path)).parent.name}"
    upstream = {
        "checkout": commit_note(root, UPSTREAM_COMMIT),
        "device": f"{device} -> {upstream_device}",
        "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"),
        "detector": f"{detector} ({folder / DETECTOR_FILE})" if folder else "none",
    }
    return estimator, version, upstream
