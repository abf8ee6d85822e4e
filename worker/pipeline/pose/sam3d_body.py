"""GPU pose backend: Meta's SAM 3D Body (MHR-70 keypoints), registered as ``"sam3d_body"``.

Upstream is facebookresearch/sam-3d-body (pinned ``UPSTREAM_COMMIT``); this module follows,
without copying:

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
  converts to BGR itself for the detector. Without a detector the whole frame is one person box.
  ``cam_int`` must be a **torch tensor** (1, 3, 3) (upstream calls ``cam_int.to(batch["img"])``);
  without it the focal length is the image diagonal (``data/utils/prepare_batch.py``), so this
  adapter always passes the pipeline's own focal (see ``set_focal``) and records it in
  ``version`` / ``camera``.
- The estimator moves every batch to ``"cuda"`` unconditionally (``recursive_to(batch,
  "cuda")``): a model on ``cuda:1`` or the CPU fails with a device mismatch. Hence the device
  rule: only ``"cuda"`` / ``"cuda:N"``; for N > 0 the adapter sets ``CUDA_VISIBLE_DEVICES`` so
  that GPU N is the process's only (``cuda``) device -- possible only before CUDA is first used
  in the process, else it says to set ``CUDA_VISIBLE_DEVICES`` for the worker instead.
- ``tools/build_detector.py`` (repository root, not inside the package; ``tools`` has no
  ``__init__.py``): ``HumanDetector(name="vitdet", device=..., path=...)``, a detectron2
  ViTDet-H that loads ``os.path.join(path, "model_final_f05665.pkl")`` (an empty ``path``
  downloads it; a folder without it fails inside detectron2's checkpointer with an
  AssertionError). The adapter checks that file first.
- ``sam_3d_body/models/heads/mhr_head.py``: keypoints are MHR joints in metres with the y and z
  axes flipped ("camera system difference"), i.e. OpenCV camera axes (x right, y down,
  z forward), body-centred; the camera frame is ``pred_keypoints_3d + pred_cam_t``.
- ``sam_3d_body/metadata/mhr70.py``: names of the 70 keypoints (``_MHR_BODY``/``_MHR_HAND``).

Install on a GPU worker (README "GPU backends"; not on PyPI, so the ``gpu`` extra stays empty).
Upstream has **no** ``setup.py`` / ``pyproject.toml``, so ``pip install -e .`` fails: the
checkout is used through ``PYTHONPATH``, which makes both ``sam_3d_body`` and ``tools``
importable::

    git clone https://github.com/facebookresearch/sam-3d-body /opt/sam-3d-body
    git -C /opt/sam-3d-body checkout b5c765a0d89d789985e186d396315e7590887b94
    export PYTHONPATH=/opt/sam-3d-body      # the worker's environment
    # + upstream INSTALL.md's dependencies and detectron2 @ a1ce2f9 in the worker's venv
    hf download facebook/sam-3d-body-dinov3 --local-dir /models/sam-3d-body-dinov3  # gated
    # ViTDet-H: /models/vitdet/model_final_f05665.pkl

``find_upstream`` checks that both come from the same checkout (another ``tools`` package on
the path would shadow upstream's).

Mapping to a PoseFrame (DESIGN §3.3, §6): body and hand come from one body model, so the hand is
the patient's own anatomical side (no image-nearest matching) and its wrist *is* the body wrist.
3D points are re-centred on the mid-hip like MediaPipe's world landmarks (camera-aligned axes;
add ``mid_hip + pred_cam_t`` for the camera frame). The model gives no per-joint confidence:
visibility is 1 for keypoints that project inside the image and 0 outside it (MHR still places
them, but they are guesses); the hand score is 1 when the tested wrist is inside the image.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.camera import DEFAULT_HFOV_DEG, focal_from_hfov, intrinsics
from worker.pipeline.pose.base import BODY_INDEX, J_BODY, J_HAND, Hand, PoseFrame, register
from worker.pipeline.pose.sam3d_body_setup import load_upstream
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


@dataclass(frozen=True)
class Focal:
    """The focal length handed to upstream as ``cam_int``.

    Attributes:
        focal_px: focal length in pixels at ``image_size``.
        image_size: (width, height) the focal length belongs to; scaled to each frame's width.
        source: where it comes from ("hfov prior 65°", "calibration", a setup's name, ...).
    """

    focal_px: float
    image_size: tuple[int, int] | None
    source: str

    def at(self, width: int, height: int) -> float:
        """The focal length for a frame (width, height) px, e.g. the worker's downscaled one."""
        if self.image_size is None:
            return self.focal_px
        return self.focal_px * width / float(self.image_size[0])


def cam_int(focal_px: float, size: tuple[int, int]) -> Any:
    """Upstream's ``cam_int``: a float32 torch tensor (1, 3, 3), principal point at the centre.

    Args:
        focal_px: focal length in pixels for this frame.
        size: (width, height) of the frame.
    """
    import torch

    if not (np.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"focal length must be a positive number of pixels, got {focal_px}")
    return torch.as_tensor(intrinsics(focal_px, size), dtype=torch.float32).unsqueeze(0)


class SAM3DBodyPoseEstimator:
    """SAM 3D Body (upstream ``SAM3DBodyEstimator``) with the patient rule of ``selection``.

    Args:
        checkpoint_path: the ``model.ckpt`` file (its folder or parent holds model_config.yaml).
        mhr_path: the MHR rig file, ``assets/mhr_model.pt`` of the checkpoint folder.
        device: ``"cuda"`` or ``"cuda:N"`` (see the device rule in the module docstring).
        detector: upstream ``HumanDetector`` name (``"vitdet"``), or None to treat the whole
            frame as one person box (only when nobody else is ever in view).
        detector_path: folder holding ``model_final_f05665.pkl`` (or that file itself);
            required when ``detector`` is set (upstream would otherwise download it).
        bbox_threshold, nms_threshold: the detector's box score and NMS thresholds.
        selection: patient thresholds.
        hfov_deg: horizontal field of view giving the focal length until ``set_focal`` is
            called (the pipeline's prior, ``camera.DEFAULT_HFOV_DEG``).
        focal_px, focal_image_size: a known focal length (px at that (w, h)), e.g. a camera
            setup's; overrides ``hfov_deg``.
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
        hfov_deg: float = DEFAULT_HFOV_DEG,
        focal_px: float | None = None,
        focal_image_size: tuple[int, int] | None = None,
        estimator: Any | None = None,
    ) -> None:
        self._bbox_thr = bbox_threshold
        self._nms_thr = nms_threshold
        self._selection = selection or SelectionParams()
        self._track: PatientTrack | None = None
        self._hfov = float(hfov_deg)
        self._focal: Focal | None = None
        if focal_px is not None:
            self.set_focal(focal_px, focal_image_size, "given")
        self.camera: dict[str, Any] = {}
        self.upstream: dict[str, Any] = {}
        if estimator is not None:
            self._estimator: Any | None = estimator
            self._base_version = f"sam_3d_body {getattr(estimator, 'version', 'injected')}"
        else:
            self._estimator, self._base_version, self.upstream = load_upstream(
                checkpoint_path, mhr_path, device, detector, detector_path
            )
        # Upstream commit and checkpoint, then the focal length of the last frame (the database
        # keeps 64 characters).
        self.version = self._base_version[:64]

    def set_focal(
        self, focal_px: float, image_size: tuple[int, int] | None, source: str = "calibration"
    ) -> None:
        """Use a known focal length (px at ``image_size`` (w, h)) for the following frames."""
        if not (np.isfinite(focal_px) and focal_px > 0):
            raise ValueError(f"focal length must be a positive number of pixels, got {focal_px}")
        size = (int(image_size[0]), int(image_size[1])) if image_size is not None else None
        self._focal = Focal(float(focal_px), size, source)

    def focal_for(self, width: int, height: int) -> Focal:
        """The focal length used for a (width, height) frame, and where it comes from."""
        if self._focal is not None:
            return Focal(self._focal.at(width, height), (width, height), self._focal.source)
        return Focal(focal_from_hfov(width, self._hfov), (width, height),
                     f"prior {self._hfov:g}° hfov")  # fmt: skip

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
        focal = self.focal_for(w, h)
        self.camera = {"focal_px": focal.focal_px, "image_size": [w, h], "source": focal.source}
        self.version = f"{self._base_version} f={focal.focal_px:.0f}px({focal.source})"[:64]
        people = self._estimator.process_one_image(
            rgb,
            cam_int=cam_int(focal.focal_px, (w, h)),
            bbox_thr=self._bbox_thr,
            nms_thr=self._nms_thr,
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


@register("sam3d_body", queue="gpu")
def _factory(**options: object) -> SAM3DBodyPoseEstimator:
    return SAM3DBodyPoseEstimator(**options)  # type: ignore[arg-type]
