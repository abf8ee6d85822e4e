"""Fake notebook/inference.py of sam-3d-objects (tests): upstream's import-time environment
access, its public ``Inference`` and the pipeline's ``compute_pointmap``."""

import os

# Upstream's first lines ("not ideal to put that here"): a KeyError outside conda.
os.environ["CUDA_HOME"] = os.environ["CONDA_PREFIX"]
os.environ["LIDRA_SKIP_INIT"] = "true"

import numpy as np


def _down_sample_img(img_3chw):
    # upstream's heuristics (InferencePipelinePointMap._down_sample_img), incl. its elif order
    max_side = max(img_3chw.shape[1], img_3chw.shape[2])
    scale = 1.0
    if max_side > 3800:
        scale = 0.125
    if max_side > 1900:
        scale = 0.25
    elif max_side > 1200:
        scale = 0.5
    step = round(1 / scale)
    return img_3chw[:, step // 2 :: step, step // 2 :: step]


def plane_pytorch3d(h, w, pitch_deg):
    """(3, H, W): the front face of a box seen by a camera pitched down, PyTorch3D axes."""
    f = 0.8 * w
    p = np.radians(pitch_deg)
    normal = np.array([0.0, -np.sin(p), np.cos(p)])  # OpenCV inward normal of the front face
    u, v = np.meshgrid(np.arange(w) - (w - 1) / 2, np.arange(h) - (h - 1) / 2)
    rays = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)
    opencv = rays / (rays @ normal)[..., None]
    return np.moveaxis(opencv * [-1.0, -1.0, 1.0], -1, 0).astype(np.float32)


class Pipeline:
    device = "cuda"  # a string: upstream's is a torch.device (a context manager)

    def compute_pointmap(self, image, pointmap=None):
        assert image.ndim == 3 and image.shape[-1] == 4 and image.dtype == np.uint8  # RGBA
        h, w = image.shape[:2]
        points = plane_pytorch3d(h, w, float(os.environ.get("FAKE_PITCH_DEG", "25")))
        if os.environ.get("FAKE_POINTMAP") == "downsampled":
            points = _down_sample_img(points)
        return {"pointmap": points, "pts_color": image[..., :3], "intrinsics": np.eye(3)}


class Inference:
    def __init__(self, config_file, compile=False):
        assert os.path.isfile(config_file)
        self._pipeline = Pipeline()

    def merge_mask_to_rgba(self, image, mask):
        mask = mask.astype(np.uint8) * 255
        return np.concatenate([image[..., :3], mask[..., None]], axis=-1)

    def __call__(self, image, mask, seed=None, pointmap=None):
        raise RuntimeError("the whole 3D generation ran: CUDA out of memory (needs >= 32 GB)")
