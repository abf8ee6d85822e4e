"""Coverage: where the colour mask and the learned mask disagree, the learned one is used.

Known answers: hand-made masks (which one wins), and a rendered scene (synthetic, ``scenes.WIDE``
tuning seed 12) whose wood-coloured carton beside the box is what the colour prior picks.
"""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline.calibration.masks import create_segmenter, iou
from worker.pipeline.calibration.wood import WoodColorParams, prefer_learned, segment_wood


def _rect(y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    m = np.zeros((90, 160), bool)
    m[y0:y1, x0:x1] = True
    return m


@pytest.mark.parametrize(
    ("colour", "learned", "expected"),
    [
        (_rect(40, 70, 40, 120), _rect(41, 70, 40, 119), False),  # they agree: colour stays
        (_rect(10, 30, 120, 150), _rect(40, 70, 40, 120), True),  # a carton, not the box
        (_rect(40, 70, 40, 80), _rect(40, 70, 40, 120), True),  # half a box (in shade)
        (_rect(40, 70, 40, 120), np.zeros((90, 160), bool), False),  # the net sees no box
        (_rect(30, 90, 0, 160), np.zeros((90, 160), bool), True),  # a table: never colour
    ],
    ids=["agree", "carton", "half", "net-empty", "table"],
)
def test_which_mask_wins(colour: np.ndarray, learned: np.ndarray, expected: bool) -> None:
    assert prefer_learned(colour, learned, WoodColorParams()) is expected


def test_carton_beside_the_box_is_not_taken_for_it() -> None:
    from worker.pipeline.calibration.scenes import WIDE, render_scene

    scene = render_scene(12, WIDE, n_frames=1)
    truth = scene.mask > 0
    colour = segment_wood(scene.frames[0], WoodColorParams()) > 0
    default = create_segmenter("wood_color").segment(scene.frames[0]) > 0
    assert iou(colour, truth) < 0.5  # the colour prior alone takes the carton
    assert iou(default, truth) >= 0.85


def test_learned_mask_of_a_large_frame_has_its_size_and_finds_the_box() -> None:
    """Above ``MASK_LONG_PX`` the learned mask is cleaned at that size and scaled up: it still
    has the frame's size and covers the true box (synthetic, tuning seed 3 at 1280 × 720)."""
    import cv2

    from worker.pipeline.calibration.boxnet import segment_box_net
    from worker.pipeline.calibration.scenes import WIDE, render_scene

    scene = render_scene(3, WIDE, n_frames=1)
    big = cv2.resize(scene.frames[0], (1280, 720), interpolation=cv2.INTER_LINEAR)
    truth = cv2.resize(scene.mask, (1280, 720), interpolation=cv2.INTER_NEAREST) > 0
    mask = segment_box_net(big)
    assert mask.shape == (720, 1280) and mask.dtype == np.uint8
    assert set(np.unique(mask)) <= {0, 2}
    assert iou(mask > 0, truth) >= 0.9
