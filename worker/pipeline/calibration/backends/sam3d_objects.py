"""SAM 3D Objects point-map source (paper §2.2).

Upstream is facebookresearch/sam-3d-objects (pinned ``UPSTREAM_COMMIT``). Its
``notebook/inference.py`` ``Inference(config_file, compile=False)`` builds an
``InferencePipelinePointMap`` (``sam3d_objects/pipeline/inference_pipeline_pointmap.py``)
whose ``run`` first calls ``compute_pointmap(rgba)`` -- the depth model (MoGe) on the image,
turned into PyTorch3D camera axes (x left, y up, z forward), returned as ``"pointmap"`` of shape
(3, H, W) at the image's full resolution -- and then the whole 3D generation (≥ 32 GB of GPU
memory). What ``Inference.__call__`` returns as ``"pointmap"`` is *downsampled* for display by
``_down_sample_img`` (×0.5 above 1200 px, ×0.25 above 1900 px: a 1920×1080 frame gives
480×270). This adapter therefore calls ``compute_pointmap`` alone, full resolution, and still
upsamples (bilinear) any smaller map it gets back to the frame's size.

Also from upstream: ``notebook/inference.py`` sets ``CUDA_HOME`` from ``CONDA_PREFIX`` when it
is imported (a KeyError outside an activated conda env): the child sets ``CONDA_PREFIX`` to the
CUDA toolkit first. Upstream pins Python 3.11, torch 2.5.1 (CUDA 12.1), pytorch3d, kaolin and
flash-attn, so, like SegMAN, it runs in its own interpreter (``python``) started by ``runner``.

The map is converted to the pipeline's OpenCV axes (x right, y down, z forward) by negating x
and y. Nothing is downloaded: the child runs with ``HF_HUB_OFFLINE=1`` (MoGe's weights must be
in the Hugging Face cache already, see README "GPU backends").
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from worker.pipeline.calibration.backends.runner import ChildSpec, gpu_env, shared_process
from worker.pipeline.calibration.masks import FRONT
from worker.pipeline.calibration.pointmap import PointMap
from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

UPSTREAM = "facebookresearch/sam-3d-objects"
UPSTREAM_COMMIT = "81a82373a3a7f4cbb00bd5b32aaf6b4d0f659ddd"
# PyTorch3D (x left, y up, z forward) -> OpenCV (x right, y down, z forward).
PYTORCH3D_TO_OPENCV = np.diag([-1.0, -1.0, 1.0])


def pytorch3d_to_opencv(points: np.ndarray) -> np.ndarray:
    """(..., 3) PyTorch3D camera-frame points -> the same points in OpenCV camera axes."""
    return np.asarray(points, float) @ PYTORCH3D_TO_OPENCV.T


def full_resolution(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A point map as (H, W, 3) at the frame's ``shape`` (H, W).

    Args:
        points: (3, h, w) as upstream returns it, or (h, w, 3); any leading size-1 axes.
        shape: the frame's (H, W).

    Returns:
        (H, W, 3) float; a smaller map (upstream's display downsampling keeps the aspect ratio)
        is upsampled bilinearly, which keeps a plane a plane, so normals stay right.

    Raises:
        BackendUnavailableError: not a point map, or not the frame's aspect ratio.

    Example:
        >>> full_resolution(np.zeros((3, 270, 480)), (1080, 1920)).shape
        (1080, 1920, 3)
    """
    pts = np.asarray(points, dtype=np.float32)
    while pts.ndim > 3 and pts.shape[0] == 1:
        pts = pts[0]
    if pts.ndim == 3 and pts.shape[0] == 3 and pts.shape[-1] != 3:
        pts = np.moveaxis(pts, 0, -1)  # (3, h, w) -> (h, w, 3)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise BackendUnavailableError(
            f"SAM 3D Objects returned a {np.shape(points)} array, not a point map."
        )
    h, w = shape
    if pts.shape[:2] == (h, w):
        return pts
    ph, pw = pts.shape[:2]
    if abs(ph / pw - h / w) > 0.02 * h / w:
        raise BackendUnavailableError(
            f"SAM 3D Objects returned a {pts.shape[:2]} point map for a {shape} frame (another "
            "aspect ratio)."
        )
    log.info("upsampling a %dx%d point map to %dx%d", pw, ph, w, h)
    return cv2.resize(pts, (w, h), interpolation=cv2.INTER_LINEAR)


class Sam3dObjectsPointMap:
    """PointMapSource backed by SAM 3D Objects' point-map step, in its own environment.

    Args:
        config_path: the checkpoint folder's ``pipeline.yaml`` (``checkpoints/hf/...``).
        repo_path: the sam-3d-objects checkout (its ``notebook/`` holds ``inference.py``).
        python: the SAM 3D Objects environment's interpreter.
        device: ``"cuda"`` or ``"cuda:N"`` (GPU N becomes the child's only GPU).
        load_timeout_s: how long loading may take (all checkpoints are loaded: minutes).
    """

    name = "sam3d_objects"

    def __init__(
        self,
        config_path: str | Path | None = None,
        repo_path: str | Path | None = None,
        python: str | Path | None = None,
        device: str = "cuda",
        load_timeout_s: float = 1800.0,
    ) -> None:
        if config_path is None or not Path(config_path).is_file():
            where = config_path or "not configured"
            raise BackendUnavailableError(
                f"The SAM 3D Objects pipeline config was not found ({where}). Download its "
                "checkpoints on the GPU worker and set BBT_SAM3D_OBJECTS_CONFIG to "
                "checkpoints/<tag>/pipeline.yaml."
            )
        inference_py = Path(repo_path) / "notebook" / "inference.py" if repo_path else None
        if inference_py is None or not inference_py.is_file():
            raise BackendUnavailableError(
                "The sam-3d-objects checkout was not found (no notebook/inference.py under "
                f"{str(repo_path or 'BBT_SAM3D_OBJECTS_REPO, not configured')!r}): clone it at "
                f"{UPSTREAM_COMMIT[:12]} on the GPU worker and set BBT_SAM3D_OBJECTS_REPO."
            )
        if python is None:
            raise BackendUnavailableError(
                "SAM 3D Objects runs in its own Python 3.11 / torch 2.5.1 environment (it cannot "
                "be imported into the worker's); create it (README, 'GPU backends') and set "
                "BBT_SAM3D_OBJECTS_PYTHON, or use the default point-map source (box_geometry)."
            )
        self.repo_path = Path(repo_path)  # type: ignore[arg-type]
        options: dict[str, Any] = {
            "config_path": str(Path(config_path).resolve()),
            "repo_path": str(self.repo_path.resolve()),
            "device": "cuda",  # the configured GPU is the child's only one (gpu_env)
        }
        spec = ChildSpec(
            model="SAM 3D Objects",
            backend="sam3d_objects",
            python=str(python),
            options=tuple(sorted(options.items())),
            env=gpu_env(device, "SAM 3D Objects"),
        )
        self._process = shared_process(spec, load_timeout_s=load_timeout_s)
        self.info = self._process.info
        log.info("SAM 3D Objects ready from %s (%s)", config_path, self.info)

    def point_map(
        self,
        rgb: np.ndarray,
        mask: np.ndarray,
        weight: np.ndarray | None = None,
        still: np.ndarray | None = None,
    ) -> PointMap:
        """(H, W, 3) RGB and (H, W) 3-class mask -> PointMap in OpenCV axes (weight and still
        unused)."""
        rgb, mask = np.asarray(rgb), np.asarray(mask)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != mask.shape:
            raise ValueError(f"expected (H, W, 3) RGB and (H, W) mask, got {rgb.shape}, "
                             f"{mask.shape}")  # fmt: skip
        _, out = self._process.call(
            "pointmap", {"rgb": np.ascontiguousarray(rgb, np.uint8), "mask": mask > 0}
        )
        if "pointmap" not in out:
            raise BackendUnavailableError("SAM 3D Objects returned no point map.")
        returned = out["pointmap"].shape
        points = pytorch3d_to_opencv(
            full_resolution(out["pointmap"], (mask.shape[0], mask.shape[1]))
        )
        details: dict[str, Any] = {
            "point_map_model": "sam3d_objects",
            "point_map_returned_shape": list(returned),
        }
        return PointMap(points=points, front=mask == FRONT, confidence=0.9, details=details)
