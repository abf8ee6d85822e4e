"""A small learned box segmenter: where the colour prior cannot tell the box from the table.

A wooden BBT box on a wooden table is one colour band to ``wood``; what tells them apart is
the box's shape, its walls' shading and its edges. The net is a four-level U-Net of about
58 000 weights (140 kB in float16), trained on rendered scenes of ``scenes.WIDE`` (synthetic, the
training seeds only: ``boxnet_train``) to give the box's mask from a frame
downscaled to ``INPUT_LONG_PX``. It runs on the CPU in a few milliseconds a frame; its weights
ship beside this module (``boxnet.pt``). Torch is imported only when it is used.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import cv2
import numpy as np

WEIGHTS = Path(__file__).with_name("boxnet.pt")
INPUT_LONG_PX = 128
CHANNELS = (8, 16, 24, 32)


def build_net() -> Any:
    """The U-Net (untrained): (N, 3, H, W) float in [-0.5, 0.5] -> (N, 1, H, W) logits; H and
    W multiples of 8."""
    import torch
    from torch import nn

    def block(cin: int, cout: int) -> nn.Sequential:
        return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout),
                             nn.ReLU(inplace=True), nn.Conv2d(cout, cout, 3, padding=1),
                             nn.BatchNorm2d(cout), nn.ReLU(inplace=True))  # fmt: skip

    class UNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            c = CHANNELS
            self.down = nn.ModuleList([block(3, c[0]), block(c[0], c[1]), block(c[1], c[2]),
                                       block(c[2], c[3])])  # fmt: skip
            self.up = nn.ModuleList([block(c[3] + c[2], c[2]), block(c[2] + c[1], c[1]),
                                     block(c[1] + c[0], c[0])])  # fmt: skip
            self.head = nn.Conv2d(c[0], 1, 1)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            skips = []
            for k, layer in enumerate(self.down):
                x = layer(x if k == 0 else nn.functional.max_pool2d(x, 2))
                skips.append(x)
            for layer, skip in zip(self.up, reversed(skips[:-1]), strict=True):
                x = nn.functional.interpolate(x, size=skip.shape[-2:], mode="bilinear")
                x = layer(torch.cat([x, skip], 1))
            return self.head(x)

    return UNet()


def to_input(rgb: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """(H, W, 3) uint8 RGB -> ((3, h8, w8) float32 in [-0.5, 0.5], (h, w) before padding):
    long side ``INPUT_LONG_PX``, padded (edge pixels) to multiples of 8."""
    h, w = rgb.shape[:2]
    s = INPUT_LONG_PX / max(h, w)
    small = cv2.resize(rgb, (max(1, round(w * s)), max(1, round(h * s))),
                       interpolation=cv2.INTER_AREA)  # fmt: skip
    sh, sw = small.shape[:2]
    padded = np.pad(small, ((0, -sh % 8), (0, -sw % 8), (0, 0)), mode="edge")
    return padded.transpose(2, 0, 1).astype(np.float32) / 255.0 - 0.5, (sh, sw)


@functools.cache
def _loaded() -> Any:
    import torch

    net = build_net()
    state = torch.load(WEIGHTS, map_location="cpu", weights_only=True)
    net.load_state_dict({k: v.float() for k, v in state.items()})
    net.eval()
    return net


def box_probability(rgb: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
    """The shipped net's box probability for one frame.

    Args:
        rgb: (H, W, 3) uint8 RGB.
        size: (width, height) of the map returned; None = the frame's own size.

    Returns:
        (H, W) float32 in [0, 1] (or ``size``'s height and width).

    Raises:
        ValueError: ``rgb`` is not (H, W, 3).
    """
    import torch

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    x, (sh, sw) = to_input(rgb)
    # A net this small is all overhead on several threads (about 6 ms a frame on one, ten
    # times that on two busy cores): run it on one, then give the process its threads back.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.inference_mode():
            logits = _loaded()(torch.from_numpy(x)[None])[0, 0, :sh, :sw].numpy()
    finally:
        torch.set_num_threads(threads)
    prob = 1.0 / (1.0 + np.exp(-logits))
    return cv2.resize(prob, size or (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)


# Chosen on the tuning scenes: at 0.5 the mask comes out 3-5 % too large (the net is trained at
# 128 px and its edges are soft); at 0.7 its area matches the box's.
THRESHOLD = 0.7
# The mask is thresholded and cleaned at most at this long side, then scaled up: the net's
# detail (128 px) is far below it, and at 1080p the full-size clean-up cost four times the net
# (about 40 ms a frame, now run on every frame: ``wood.prefer_learned``).
MASK_LONG_PX = 640


def segment_box_net(rgb: np.ndarray, threshold: float = THRESHOLD) -> np.ndarray:
    """The net's box mask: the largest component of probability >= ``threshold``, holes filled.

    Args:
        rgb: (H, W, 3) uint8 RGB frame.
        threshold: probability above which a pixel is box.

    Returns:
        (H, W) uint8 in {0, 2} (``masks.REST``; the front face comes from the fitted model).
    """
    from worker.pipeline.calibration.masks import REST
    from worker.pipeline.calibration.wood import fill_holes

    h, w = np.shape(rgb)[:2]
    s = min(1.0, MASK_LONG_PX / max(h, w))
    work = (max(1, round(w * s)), max(1, round(h * s)))
    m = (box_probability(rgb, work) >= threshold).astype(np.uint8) * 255
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.zeros((h, w), np.uint8)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    filled = fill_holes((lab == best).astype(np.uint8) * np.uint8(255))
    if work != (w, h):
        filled = np.asarray(cv2.resize(filled, (w, h), interpolation=cv2.INTER_NEAREST))
    return (filled > 0).astype(np.uint8) * np.uint8(REST)  # uint8 throughout (as wood's)


class BoxNetSegmenter:
    """The learned box mask alone (``segment_box_net``); registered as ``box_net``."""

    name = "box_net"

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 in {0, 2}."""
        return segment_box_net(rgb)
