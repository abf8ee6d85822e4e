"""Fake mmseg.apis (tests): upstream's signatures; segments a BGR image by colour.

Blue pixels (B > 128) are the front face (1), green ones (G > 128) the rest of the box (2).
FAKE_SEGMAN_CLASSES=7 returns an out-of-range class; a frame whose first pixel is (1, 2, 3)
raises like a CUDA error.
"""

import os

import numpy as np


class Model:
    def __init__(self, config, checkpoint, device):
        self.config, self.checkpoint, self.device = config, checkpoint, device


def init_segmentor(config, checkpoint=None, device="cuda:0", CLASSES=None, PALETTE=None):
    print("fake init_segmentor on", device, "visible", os.environ.get("CUDA_VISIBLE_DEVICES"))
    return Model(config, checkpoint, device)


def inference_segmentor(model, imgs):
    img = imgs[0] if isinstance(imgs, list) else imgs
    if tuple(img[0, 0]) == (1, 2, 3):
        raise RuntimeError("CUDA error: an illegal memory access was encountered")
    out = np.zeros(img.shape[:2], np.int64)
    out[img[..., 0] > 128] = 1
    out[img[..., 1] > 128] = 2
    if os.environ.get("FAKE_SEGMAN_CLASSES"):
        out[0, 0] = int(os.environ["FAKE_SEGMAN_CLASSES"])
    return [out]
