"""Box masks: the segmenter Protocol and the paper's filter, majority vote and best frame (§2.2).

A box segmenter maps an RGB frame to a 3-class mask M in {0 background, 1 front face of the
box, 2 rest of the box (including what a hand hides)}; M_box = M > 0.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from worker.pipeline.errors import CalibrationError
from worker.pipeline.registry import Registry

log = logging.getLogger(__name__)

BACKGROUND, FRONT, REST = 0, 1, 2


class BoxSegmenter(Protocol):
    """Per-frame 3-class box segmentation."""

    name: str

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 mask in {0, 1, 2}."""
        ...


@functools.cache
def _load_builtins() -> None:
    from worker.pipeline.calibration.backends.segman import SegmanSegmenter
    from worker.pipeline.calibration.boxnet import BoxNetSegmenter
    from worker.pipeline.calibration.wood import WoodColorSegmenter

    register_segmenter("wood_color", WoodColorSegmenter)
    register_segmenter("box_net", BoxNetSegmenter)
    register_segmenter("segman", SegmanSegmenter)


SEGMENTERS: Registry[BoxSegmenter] = Registry("box segmenter", CalibrationError, _load_builtins)
register_segmenter = SEGMENTERS.register
available_segmenters = SEGMENTERS.names
create_segmenter = SEGMENTERS.create


@dataclass(frozen=True)
class ConsensusParams:
    """The paper's mask filter.

    Attributes:
        tau: minimum IoU of a frame's box mask with the pixel-wise median mask.
        min_area_frac: a box mask smaller than this fraction of the image counts as empty.
    """

    tau: float = 0.85
    min_area_frac: float = 0.002


@dataclass(frozen=True)
class Consensus:
    """Result of filter + vote.

    Attributes:
        mask: (H, W) uint8 3-class majority vote M_hat over the kept frames.
        kept: (T,) bool, frames that passed the filter.
        ious: (T,) IoU of each M_t^box with M_hat^box.
        best: index t* of the best frame (argmax IoU over all frames).
    """

    mask: np.ndarray
    kept: np.ndarray
    ious: np.ndarray
    best: int

    @property
    def box(self) -> np.ndarray:
        return self.mask > 0

    @property
    def front(self) -> np.ndarray:
        return self.mask == FRONT


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two boolean masks of the same shape; 0 when both are empty."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def n_components(box: np.ndarray) -> int:
    """Number of 8-connected foreground components of a boolean mask."""
    n, _ = cv2.connectedComponents(np.asarray(box, np.uint8), connectivity=8)
    return int(n) - 1


def median_mask(boxes: np.ndarray) -> np.ndarray:
    """Pixel-wise median of binary masks (T, H, W) -> (H, W) bool (ties count as box)."""
    return np.asarray(boxes, bool).mean(axis=0) >= 0.5


def majority_vote(masks: np.ndarray) -> np.ndarray:
    """Per-pixel most frequent label of (T, H, W) 3-class masks -> (H, W) uint8.

    Ties go to the lower label (background before front before rest).
    """
    masks = np.asarray(masks, np.uint8)
    counts = np.stack([(masks == k).sum(axis=0) for k in (BACKGROUND, FRONT, REST)])
    return counts.argmax(axis=0).astype(np.uint8)


def consensus(masks: Sequence[np.ndarray] | np.ndarray, params: ConsensusParams) -> Consensus:
    """The paper's filter, majority vote and best frame.

    Keeps frames whose box mask is one 8-connected component and whose IoU with the pixel-wise
    median box mask is >= tau; votes over them; t* = argmax_t IoU(M_t^box, M_hat^box).

    Args:
        masks: T masks (H, W) uint8 in {0, 1, 2}.
        params: tau and the empty-mask threshold.

    Returns:
        Consensus.

    Raises:
        CalibrationError: no masks, or no frame passes the filter.
    """
    stack = np.asarray(masks, np.uint8)
    if stack.ndim != 3 or len(stack) == 0:
        raise CalibrationError("No frames to look for the box in.")
    boxes = stack > 0
    med = median_mask(boxes)
    min_px = params.min_area_frac * boxes[0].size
    kept = np.array(
        [b.sum() >= min_px and n_components(b) == 1 and iou(b, med) >= params.tau for b in boxes]
    )
    if not kept.any():
        raise CalibrationError(
            "The box could not be found consistently in the video. Make sure the whole box is in "
            "view, or calibrate by hand by clicking its four top corners."
        )
    voted = majority_vote(stack[kept])
    ious = np.array([iou(b, voted > 0) for b in boxes])
    best = int(np.argmax(ious))
    log.debug("consensus: kept %d/%d frames, best %d (IoU %.3f)", kept.sum(), len(kept), best,
              ious[best])  # fmt: skip
    return Consensus(voted, kept, ious, best)


def mask_agreement(masks: Sequence[np.ndarray], con: Consensus) -> np.ndarray:
    """(h, w) fraction in [0, 1] of the kept frames whose box mask agrees with the vote at each
    pixel (working size, as voted): where a hand often hid the box the vote is a coin toss."""
    kept_boxes = np.asarray(masks, np.uint8)[con.kept] > 0
    return np.asarray((kept_boxes == con.box).mean(axis=0))


def agreement_weight(agree: np.ndarray, full: float, size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 per-pixel trust in [0, 1] for the box fit, at the frame's ``size`` (W, H),
    from ``mask_agreement`` (h, w): half agreeing gives 0, ``full`` or more 1, linear between,
    so the fit does not lean on pixels the vote was unsure of."""
    weight = np.clip((agree - 0.5) / (full - 0.5), 0.0, 1.0).astype(np.float32)
    return cv2.resize(weight, size, interpolation=cv2.INTER_LINEAR)
