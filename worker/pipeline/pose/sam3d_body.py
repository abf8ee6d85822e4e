"""GPU pose backend: Meta's SAM 3D Body (MHR-70 keypoints), registered as ``"sam3d_body"``.

Upstream is facebookresearch/sam-3d-body; this module follows, without copying:

- ``sam_3d_body/__init__.py``: exports ``load_sam_3d_body`` and ``SAM3DBodyEstimator``.
- ``sam_3d_body/build_models.py``: ``load_sam_3d_body(checkpoint_path, device="cuda",
  mhr_path="")`` returns ``(model, model_cfg)``; it reads ``model_config.yaml`` from the
  checkpoint's folder (or its parent) and the MHR rig from ``mhr_path`` (``assets/mhr_model.pt``
  in the Hugging Face checkpoint folders ``facebook/sam-3d-body-dinov3`` / ``-vith``).
- ``sam_3d_body/sam_3d_body_estimator.py``: ``SAM3DBodyEstimator(sam_3d_body_model=...,
  model_cfg=..., human_detector=None, human_segmentor=None, fov_estimator=None)`` and
  ``process_one_image(img, bboxes=None, masks=None, cam_int=None, det_cat_id=0, bbox_thr=0.5,
  nms_thr=0.3, use_mask=False, ...)`` -> one dict per person with ``pred_keypoints_3d`` (70, 3),
  ``pred_keypoints_2d`` (70, 2), ``pred_cam_t`` (3,), ``bbox`` (4,) xyxy, ``focal_length``, ...
  A numpy image is taken as **RGB** (a path is read as BGR and converted); the estimator
  converts to BGR itself for the detector. Without a detector the whole frame is one person box;
  without an FOV estimator the focal length defaults to the image diagonal. Note: the upstream
  estimator moves its batch to ``"cuda"`` unconditionally, so ``device="cpu"`` is for tests and
  debugging with a patched upstream only.
- ``tools/build_detector.py`` (repository root, not inside the package): ``HumanDetector(
  name="vitdet", device=..., path=...)``, a detectron2 ViTDet-H that returns boxes only, no
  scores. With an empty ``path`` it downloads its weights, so here ``detector_path`` is required.
- ``sam_3d_body/models/heads/mhr_head.py``: keypoints are MHR joints in metres with the y and z
  axes flipped ("camera system difference"), i.e. OpenCV camera axes (x right, y down,
  z forward), body-centred; the camera frame is ``pred_keypoints_3d + pred_cam_t``.
- ``sam_3d_body/metadata/mhr70.py``: names of the 70 keypoints (``_MHR_BODY``/``_MHR_HAND``).

Install on a GPU worker (not on PyPI, so the ``gpu`` extra stays empty):
    1. PyTorch with CUDA, then upstream's INSTALL.md dependencies, and detectron2
       (``pip install 'git+https://github.com/facebookresearch/detectron2.git'``) for ViTDet.
    2. ``git clone https://github.com/facebookresearch/sam-3d-body`` and ``pip install -e .``
       inside it, or put the checkout on ``PYTHONPATH`` (its ``tools/`` must be importable for
       the detector).
    3. ``huggingface-cli download facebook/sam-3d-body-dinov3 --local-dir <dir>`` (gated: accept
       the licence first) and point ``checkpoint_path`` at ``<dir>/model.ckpt`` and ``mhr_path``
       at ``<dir>/assets/mhr_model.pt``; put ViTDet's ``model_final_f05665.pkl`` in a folder
       and point ``detector_path`` at it.

Mapping to a PoseFrame (DESIGN §3.3, §6): body and hand come from one body model, so the hand is
the patient's own anatomical side (no image-nearest matching) and its wrist *is* the body wrist.
3D points are re-centred on the mid-hip like MediaPipe's world landmarks (camera-aligned axes;
add ``mid_hip + pred_cam_t`` for the camera frame). The model gives no per-joint confidence:
visibility is 1 for keypoints that project inside the image and 0 outside it (MHR still places
them, but they are guesses); the hand score is 1 when the tested wrist is inside the image.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.pose.base import BODY_INDEX, J_BODY, J_HAND, Hand, PoseFrame, register
from worker.pipeline.pose.selection import PatientTrack, SelectionParams

log = logging.getLogger(__name__)

N_MHR = 70
# MHR-70 numbers of BODY_JOINTS (left/right shoulder, elbow, wrist, hip), from mhr70.py.
_MHR_BODY = (5, 6, 7, 8, 62, 41, 9, 10)
# MHR-70 numbers of the 21 hand joints in MediaPipe order (wrist, thumb CMC..TIP, index
# MCP..TIP, middle, ring, little). MHR counts each finger tip-first ("tip", "first joint",
# "second joint", "third joint" = nearest the wrist), so each finger is reversed. The thumb's
# "third joint" (24/45) stands in for the CMC; mhr70.py notes it does not match COCO-WholeBody's.
_MHR_HAND: dict[Hand, tuple[int, ...]] = {
    "right": (41, 24, 23, 22, 21, 28, 27, 26, 25, 32, 31, 30, 29, 36, 35, 34, 33, 40, 39, 38, 37),
    "left": (62, 45, 44, 43, 42, 49, 48, 47, 46, 53, 52, 51, 50, 57, 56, 55, 54, 61, 60, 59, 58),
}
_HIPS = (BODY_INDEX["left_hip"], BODY_INDEX["right_hip"])


def _as_array(x: Any) -> np.ndarray:
    """numpy float array from a numpy array or a torch tensor (some upstream forks keep them)."""
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    return np.asarray(x, dtype=float)


def _inside(points: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    w, h = image_size
    x, y = points[:, 0], points[:, 1]
    return np.isfinite(points).all(axis=1) & (x >= 0) & (x < w) & (y >= 0) & (y < h)


def mhr70_to_frame(
    keypoints_3d: np.ndarray,
    keypoints_2d: np.ndarray,
    hand: Hand,
    image_size: tuple[int, int],
    score: float = 1.0,
) -> PoseFrame:
    """Map one person's MHR-70 keypoints to a PoseFrame.

    Args:
        keypoints_3d: (70, 3) metres, OpenCV axes, body-centred (``pred_keypoints_3d``).
        keypoints_2d: (70, 2) pixels in the same image (``pred_keypoints_2d``).
        hand: the tested side; its 21 joints are the patient's own anatomical hand.
        image_size: (width, height) px, to tell keypoints inside the image from guesses.
        score: confidence of the detection in [0, 1] (the model gives none: 1.0).

    Returns:
        PoseFrame with 3D points re-centred on the mid-hip; the hand's wrist is the body's.

    Example:
        >>> kp = np.zeros((70, 3)); kp[41] = (0.3, -0.1, 0.0)
        >>> f = mhr70_to_frame(kp, np.full((70, 2), 10.0), "right", (64, 48))
        >>> bool(np.allclose(f.hand_world[0], f.body_world[5]))
        True
    """
    kp3 = np.asarray(keypoints_3d, dtype=float)
    kp2 = np.asarray(keypoints_2d, dtype=float)
    if kp3.ndim != 2 or kp3.shape[0] < N_MHR or kp3.shape[1] != 3:
        raise ValueError(f"keypoints_3d must be (70, 3), got {kp3.shape}")
    if kp2.ndim != 2 or kp2.shape[0] < N_MHR or kp2.shape[1] < 2:
        raise ValueError(f"keypoints_2d must be (70, 2), got {kp2.shape}")
    if hand not in _MHR_HAND:
        raise ValueError(f"hand must be 'left' or 'right', got {hand!r}")
    kp3, kp2 = kp3[:N_MHR], kp2[:N_MHR, :2]
    body_idx, hand_idx = list(_MHR_BODY), list(_MHR_HAND[hand])
    origin = kp3[[_MHR_BODY[i] for i in _HIPS]].mean(axis=0)
    body_world = kp3[body_idx] - origin
    hand_world = kp3[hand_idx] - origin
    body_image, hand_image = kp2[body_idx], kp2[hand_idx]
    body_vis = np.where(_inside(body_image, image_size), float(score), 0.0)
    wrist_in = bool(_inside(hand_image[:1], image_size)[0])
    note = "" if wrist_in else f"{hand} hand outside the image"
    assert body_world.shape == (J_BODY, 3) and hand_world.shape == (J_HAND, 3)
    return PoseFrame(
        body_world=body_world,
        body_image=body_image,
        body_visibility=body_vis,
        hand_world=hand_world,
        hand_image=hand_image,
        hand_score=float(score) if wrist_in else 0.0,
        note=note,
    )


class SAM3DBodyPoseEstimator:
    """SAM 3D Body (upstream ``SAM3DBodyEstimator``) with the patient rule of ``selection``.

    Args:
        checkpoint_path: the ``model.ckpt`` file (its folder or parent holds model_config.yaml).
        mhr_path: the MHR rig file, ``assets/mhr_model.pt`` of the checkpoint folder.
        device: ``"cuda"`` (or ``"cuda:N"``); ``"cpu"`` only when asked for explicitly.
        detector: upstream ``HumanDetector`` name (``"vitdet"``), or None to treat the whole
            frame as one person box (only when nobody else is ever in view).
        detector_path: folder with the detector's weights (required when ``detector`` is set:
            upstream would otherwise download them).
        bbox_threshold, nms_threshold: the detector's box score and NMS thresholds.
        selection: patient thresholds.
        estimator: an already-built upstream estimator (anything with ``process_one_image``);
            skips all loading (tests, or a worker that shares one model).
    """

    name = "sam3d_body"

    def __init__(
        self,
        checkpoint_path: str | Path | None = None,
        mhr_path: str | Path | None = None,
        device: str = "cuda",
        detector: str | None = "vitdet",
        detector_path: str | Path | None = None,
        bbox_threshold: float = 0.5,
        nms_threshold: float = 0.3,
        selection: SelectionParams | None = None,
        estimator: Any | None = None,
    ) -> None:
        self._bbox_thr = bbox_threshold
        self._nms_thr = nms_threshold
        self._selection = selection or SelectionParams()
        self._track: PatientTrack | None = None
        if estimator is not None:
            self._estimator: Any | None = estimator
            self.version = f"sam_3d_body {getattr(estimator, 'version', 'injected')}"
            return
        self._estimator, self.version = _load(
            checkpoint_path, mhr_path, device, detector, detector_path
        )

    def reset(self) -> None:
        self._track = None

    def close(self) -> None:
        self._estimator = None

    def estimate(self, rgb: np.ndarray, hand: Hand) -> PoseFrame:
        """Args: rgb (H, W, 3) uint8, upright; hand: the tested side."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
        if self._estimator is None:
            raise RuntimeError("SAM3DBodyPoseEstimator was closed")
        h, w = rgb.shape[:2]
        if self._track is None:
            self._track = PatientTrack(w, self._selection)
        people = self._estimator.process_one_image(
            rgb, bbox_thr=self._bbox_thr, nms_thr=self._nms_thr
        )
        if not people:
            return PoseFrame.empty("no person detected")
        frames = [
            mhr70_to_frame(
                _as_array(p["pred_keypoints_3d"]), _as_array(p["pred_keypoints_2d"]), hand, (w, h)
            )
            for p in people
        ]
        for i in self._candidate_order(frames, w):
            f = frames[i]
            if self._track.accept(f.body_image, f.body_visibility):
                return f
        return PoseFrame.empty("another person in view (not the patient)")

    def _candidate_order(self, frames: list[PoseFrame], width: int) -> list[int]:
        # Nearest the patient's track first (the image centre before it locks): PatientTrack
        # changes only when it accepts, so trying people in turn is safe.
        assert self._track is not None
        ls, rs = BODY_INDEX["left_shoulder"], BODY_INDEX["right_shoulder"]
        track = self._track.centre

        def distance(i: int) -> float:
            centre = 0.5 * (frames[i].body_image[ls] + frames[i].body_image[rs])
            d = abs(centre[0] - width / 2.0) if track is None else np.linalg.norm(centre - track)
            return float(d) if np.isfinite(d) else np.inf

        return sorted(range(len(frames)), key=distance)


def _load(
    checkpoint_path: str | Path | None,
    mhr_path: str | Path | None,
    device: str,
    detector: str | None,
    detector_path: str | Path | None,
) -> tuple[Any, str]:
    """Build the upstream estimator, or raise BackendUnavailableError saying what to fix."""
    if not (device == "cpu" or device.startswith("cuda")):
        raise BackendUnavailableError(
            f"SAM 3D Body: device must be 'cuda' or 'cpu', not {device!r}."
        )
    try:
        import sam_3d_body
        from sam_3d_body import SAM3DBodyEstimator, load_sam_3d_body
    except ImportError as exc:
        raise BackendUnavailableError(
            "SAM 3D Body is not installed (Python package 'sam_3d_body' not importable): clone "
            "facebookresearch/sam-3d-body on the GPU worker and `pip install -e .` it (see "
            f"worker/pipeline/pose/sam3d_body.py), or choose the 'mediapipe' backend. ({exc})"
        ) from exc
    for what, path, hint in (
        ("checkpoint", checkpoint_path, "model.ckpt of facebook/sam-3d-body-dinov3"),
        ("MHR model", mhr_path, "assets/mhr_model.pt beside the checkpoint"),
    ):
        if not path or not Path(path).is_file():
            raise BackendUnavailableError(
                f"SAM 3D Body {what} file not found at {str(path or '(not set)')!r}: download "
                f"it ({hint}) and set its path in the settings."
            )
    if detector and (not detector_path or not Path(detector_path).exists()):
        raise BackendUnavailableError(
            f"SAM 3D Body detector {detector!r} weights not found at "
            f"{str(detector_path or '(not set)')!r}: set detector_path to the folder holding "
            "them, or detector=None to treat the whole frame as the patient."
        )
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise BackendUnavailableError(
                "SAM 3D Body needs a CUDA GPU and none is available here: run it on a GPU "
                "worker, pass device='cpu' explicitly (very slow), or choose 'mediapipe'."
            )
    log.info("loading SAM 3D Body from %s on %s", checkpoint_path, device)
    model, model_cfg = load_sam_3d_body(str(checkpoint_path), device=device, mhr_path=str(mhr_path))
    human_detector = None
    if detector:
        try:
            from tools.build_detector import HumanDetector
        except ImportError as exc:
            raise BackendUnavailableError(
                "SAM 3D Body's detector lives in the repository's tools/ folder, which is not "
                "importable: put the sam-3d-body checkout on PYTHONPATH, or set detector=None."
            ) from exc
        human_detector = HumanDetector(name=detector, device=device, path=str(detector_path))
    estimator = SAM3DBodyEstimator(
        sam_3d_body_model=model, model_cfg=model_cfg, human_detector=human_detector
    )
    upstream = getattr(sam_3d_body, "__version__", "?")
    version = f"sam_3d_body {upstream} ({Path(str(checkpoint_path)).parent.name})"
    return estimator, version


@register("sam3d_body", queue="gpu")
def _factory(**options: object) -> SAM3DBodyPoseEstimator:
    return SAM3DBodyPoseEstimator(**options)  # type: ignore[arg-type]
