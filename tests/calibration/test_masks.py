"""The paper's filter, majority vote and best frame on hand-made masks."""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline.calibration.masks import (
    ConsensusParams,
    consensus,
    create_segmenter,
    iou,
    majority_vote,
    median_mask,
    n_components,
)
from worker.pipeline.errors import CalibrationError


def box_mask(shift: int = 0, hole: bool = False, blob: bool = False) -> np.ndarray:
    m = np.zeros((40, 60), np.uint8)
    m[20:30, 10 + shift : 50 + shift] = 1  # front face
    m[10:20, 12 + shift : 48 + shift] = 2  # rest of box
    if hole:
        m[12:18, 20:28] = 0  # a hand hides part of the box
    if blob:
        m[0:3, 0:3] = 2  # a second, disconnected component
    return m


def test_iou_and_components() -> None:
    a = np.zeros((4, 4), bool)
    a[:2] = True
    b = np.zeros((4, 4), bool)
    b[1:3] = True
    assert iou(a, b) == pytest.approx(1 / 3)
    assert iou(np.zeros((2, 2)), np.zeros((2, 2))) == 0.0
    diag = np.eye(3, dtype=bool)
    assert n_components(diag) == 1  # 8-connectivity joins diagonal neighbours
    assert n_components(box_mask(blob=True) > 0) == 2


def test_median_and_vote() -> None:
    stack = np.array([box_mask(), box_mask(), box_mask(hole=True)])
    assert (median_mask(stack > 0) == (box_mask() > 0)).all()
    assert (majority_vote(stack) == box_mask()).all()


def test_filter_drops_outliers_and_picks_best_frame() -> None:
    masks = [box_mask(hole=True), box_mask(), box_mask(blob=True), box_mask(shift=8),
             box_mask(hole=True), box_mask(), box_mask()]  # fmt: skip
    con = consensus(masks, ConsensusParams(tau=0.8))
    assert con.kept.tolist() == [True, True, False, False, True, True, True]
    assert (con.mask == box_mask()).all()  # the hand's hole is voted away
    assert con.best == 1  # first frame equal to the vote
    assert con.ious[con.best] == 1.0
    assert con.front.sum() == (box_mask() == 1).sum()


def test_tau_is_configurable() -> None:
    masks = [box_mask(), box_mask(), box_mask(shift=3)]
    assert consensus(masks, ConsensusParams(tau=0.7)).kept.all()
    assert not consensus(masks, ConsensusParams(tau=0.99)).kept[2]


def test_no_box_raises() -> None:
    with pytest.raises(CalibrationError):
        consensus([np.zeros((10, 10), np.uint8)] * 3, ConsensusParams())
    with pytest.raises(CalibrationError):
        consensus([], ConsensusParams())


def test_unknown_segmenter() -> None:
    with pytest.raises(CalibrationError, match="Unknown box segmenter"):
        create_segmenter("nope")


def test_a_frame_filling_colour_mask_is_taken_for_a_table() -> None:
    from worker.pipeline.calibration.wood import WoodColorParams, looks_like_table

    p = WoodColorParams()
    box = np.zeros((90, 160), bool)
    box[40:70, 40:120] = True  # a box: 17 % of the frame, clear of its edges
    cut = np.zeros((90, 160), bool)
    cut[50:, 100:] = True  # a box cut off by the bottom right corner: two edges, 17 %
    table = np.zeros((90, 160), bool)
    table[30:, :] = True  # the lower two thirds of the frame: three edges
    small_table = np.zeros((90, 160), bool)
    small_table[70:, :] = True  # a strip along the bottom: 22 %, but three edges
    assert not looks_like_table(box, p) and not looks_like_table(cut, p)
    assert looks_like_table(table, p) and looks_like_table(small_table, p)


def test_learned_segmenter_is_registered() -> None:
    seg = create_segmenter("box_net")
    mask = seg.segment(np.full((36, 64, 3), 128, np.uint8))  # an even grey frame: no box
    assert mask.shape == (36, 64) and mask.dtype == np.uint8 and not mask.any()
