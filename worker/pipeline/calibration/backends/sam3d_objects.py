"""SAM 3D Objects point-map source (paper §2.2).

SAM 3D Objects reconstructs the masked object from one image; its pipeline also returns the
scene point map it conditions on (MoGe), (H, W, 3) in PyTorch3D camera axes: x left, y up,
z forward. This adapter converts it to the pipeline's OpenCV axes (x right, y down, z forward)
by negating x and y. It needs the ``sam-3d-objects`` code (its ``notebook/inference.py``), its
``pipeline.yaml`` and checkpoints on local disk and a large GPU (≥ 32 GB); nothing is downloaded.
"""

from __future__ import annotations

import importlib
import logging
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from worker.pipeline.calibration.masks import FRONT
from worker.pipeline.calibration.pointmap import PointMap
from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

# PyTorch3D (x left, y up, z forward) -> OpenCV (x right, y down, z forward).
PYTORCH3D_TO_OPENCV = np.diag([-1.0, -1.0, 1.0])


def pytorch3d_to_opencv(points: np.ndarray) -> np.ndarray:
    """(..., 3) PyTorch3D camera-frame points -> the same points in OpenCV camera axes."""
    return np.asarray(points, float) @ PYTORCH3D_TO_OPENCV.T


def _inference_module(repo_path: Path | None) -> ModuleType:
    if repo_path is not None:
        nb = str(Path(repo_path) / "notebook")
        if nb not in sys.path:
            sys.path.append(nb)
    try:
        return importlib.import_module("inference")
    except ImportError as exc:
        raise BackendUnavailableError(
            "SAM 3D Objects is not installed here (its notebook/inference.py could not be "
            "imported). Install it on a GPU worker and set its repository path, or use the "
            "default point-map source (box_geometry)."
        ) from exc


class Sam3dObjectsPointMap:
    """PointMapSource backed by SAM 3D Objects.

    Args:
        config_path: the checkpoint folder's ``pipeline.yaml``.
        repo_path: the sam-3d-objects checkout (its ``notebook/`` holds ``inference.py``).
        seed: the model's sampling seed.
        output_key: key of the point map in the model's output dict.
        inference: an already built ``Inference`` object (injected in tests).
    """

    name = "sam3d_objects"

    def __init__(
        self,
        config_path: str | Path | None = None,
        repo_path: str | Path | None = None,
        seed: int = 42,
        output_key: str = "pointmap",
        inference: Any = None,
    ) -> None:
        self.seed = seed
        self.output_key = output_key
        if inference is not None:
            self._inference = inference
            return
        if config_path is None or not Path(config_path).is_file():
            where = config_path or "not configured"
            raise BackendUnavailableError(
                f"The SAM 3D Objects pipeline config was not found ({where}). Download its "
                "checkpoints on the GPU worker and configure the path to "
                "checkpoints/<tag>/pipeline.yaml."
            )
        module = _inference_module(Path(repo_path) if repo_path else None)
        self._inference = module.Inference(str(config_path), compile=False)
        log.info("SAM 3D Objects loaded from %s", config_path)

    def point_map(
        self, rgb: np.ndarray, mask: np.ndarray, weight: np.ndarray | None = None
    ) -> PointMap:
        """(H, W, 3) RGB and (H, W) 3-class mask -> PointMap in OpenCV axes (weight unused)."""
        rgb, mask = np.asarray(rgb), np.asarray(mask)
        if rgb.shape[:2] != mask.shape:
            raise ValueError(f"mask {mask.shape} does not match the frame {rgb.shape[:2]}")
        output = self._inference(rgb, (mask > 0), seed=self.seed)
        try:
            raw = output[self.output_key]
        except (KeyError, TypeError) as exc:
            raise BackendUnavailableError(
                f"SAM 3D Objects returned no {self.output_key!r} point map; this version of the "
                "model is not supported."
            ) from exc
        pts = raw.detach().cpu().numpy() if hasattr(raw, "detach") else np.asarray(raw)
        pts = np.squeeze(pts)
        if pts.ndim == 3 and pts.shape[0] == 3 and pts.shape[-1] != 3:
            pts = np.moveaxis(pts, 0, -1)  # (3, H, W) -> (H, W, 3)
        if pts.shape[:2] != mask.shape:
            raise BackendUnavailableError(
                f"SAM 3D Objects returned a {pts.shape} point map for a {mask.shape} frame."
            )
        points = pytorch3d_to_opencv(pts)
        return PointMap(points=points, front=mask == FRONT, confidence=0.9,
                        details={"point_map_model": "sam3d_objects"})  # fmt: skip
