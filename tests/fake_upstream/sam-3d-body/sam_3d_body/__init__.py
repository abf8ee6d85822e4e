"""Fake ``sam_3d_body`` (tests): upstream's names, call signatures and failure modes only."""

import os

import numpy as np

__version__ = "fake"
CALLS: dict = {}


class FakeModel:
    def __init__(self, device: str) -> None:
        self.device = device


def load_sam_3d_body(checkpoint_path="", device="cuda", mhr_path=""):
    CALLS["load"] = dict(
        checkpoint_path=checkpoint_path,
        device=str(device),
        mhr_path=mhr_path,
        cuda_visible_devices=os.environ.get("CUDA_VISIBLE_DEVICES"),
    )
    return FakeModel(str(device)), "CFG"


class SAM3DBodyEstimator:
    def __init__(
        self,
        sam_3d_body_model,
        model_cfg,
        human_detector=None,
        human_segmentor=None,
        fov_estimator=None,
    ):
        CALLS["estimator"] = dict(
            sam_3d_body_model=sam_3d_body_model, model_cfg=model_cfg, human_detector=human_detector
        )
        self.model = sam_3d_body_model
        self.outputs: list = []  # what the next frames return (tests queue them)

    def process_one_image(
        self,
        img,
        bboxes=None,
        masks=None,
        cam_int=None,
        det_cat_id=0,
        bbox_thr=0.5,
        nms_thr=0.3,
        use_mask=False,
    ):
        # Upstream: batch = recursive_to(batch, "cuda"), whatever device the model is on.
        if self.model.device not in ("cuda", "cuda:0"):
            raise RuntimeError(
                "Expected all tensors to be on the same device, but found at least two "
                f"devices, cuda:0 and {self.model.device}!"
            )
        h, w = img.shape[:2]
        if cam_int is not None:
            cam_int = cam_int.to("cpu")  # upstream: cam_int.to(batch["img"]); numpy has no .to
            focal = float(cam_int[0, 0, 0])
        else:
            focal = float(np.hypot(w, h))  # upstream's default intrinsics: the diagonal
        CALLS.setdefault("frames", []).append(
            dict(shape=img.shape, focal=focal, bbox_thr=bbox_thr, nms_thr=nms_thr)
        )
        return self.outputs.pop(0) if self.outputs else []
