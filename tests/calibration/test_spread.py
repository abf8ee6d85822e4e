"""The per-frame pitch spread that decides borderline box estimates (``spread``, ``box_trust``)."""

from __future__ import annotations

import numpy as np

from worker.pipeline.calibration.automatic import BOX_MAX_SPREAD_DEG, box_trust, needs_spread
from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.pointmap import raycast
from worker.pipeline.calibration.spread import frame_pitch, frame_pitch_spread, spread_frames


def _model_mask(pitch_deg: float) -> np.ndarray:
    """(360, 640) 3-class mask of the box model seen by a camera of this pitch (synthetic)."""
    pose = BoxPose(pitch_deg, 2.0, 8.0, 0.9, 320.0, 190.0, 500.0, (640, 360))
    return raycast(pose)[1]


def test_spread_frames_are_evenly_spread_over_the_kept_ones() -> None:
    kept = np.array([True, False, True, True, True, True, False])
    assert spread_frames(kept, 4) == [0, 2, 4, 5]
    assert spread_frames(kept, 10) == [0, 2, 3, 4, 5]
    assert spread_frames(np.zeros(3, bool), 4) == []


def test_single_frame_fit_recovers_the_model_pitch() -> None:
    p = frame_pitch(_model_mask(30.0))
    assert p is not None and abs(p - 30.0) < 1.5
    assert frame_pitch(np.zeros((360, 640), np.uint8)) is None


def test_spread_is_the_range_of_the_single_frame_pitches() -> None:
    a, b = _model_mask(20.0), _model_mask(35.0)
    small = [np.ascontiguousarray(m[::2, ::2]) for m in (a, a, b)]  # the working resolution
    spread, pitches = frame_pitch_spread(small, np.array([True, False, True]), (640, 360))
    assert len(pitches) == 2
    assert abs(spread - 15.0) < 3.0
    same, _ = frame_pitch_spread(small[:2], np.array([True, True]), (640, 360))
    assert same == 0.0
    lone, _ = frame_pitch_spread(small, np.array([True, False, False]), (640, 360))
    assert lone == float("inf")


def test_borderline_box_is_trusted_only_when_single_frames_agree() -> None:
    assert needs_spread(0.4) and not needs_spread(0.2) and not needs_spread(0.6)
    assert box_trust(0.4, 4, 4, 30.0, 2.0, BOX_MAX_SPREAD_DEG - 0.5) == []
    wide = box_trust(0.4, 4, 4, 30.0, 2.0, BOX_MAX_SPREAD_DEG + 0.5)
    assert len(wide) == 1 and "differ by 2.0°" in wide[0]
    assert box_trust(0.4, 4, 4, 30.0, 2.0) != []  # not measured: not trusted
    assert box_trust(0.2, 4, 4, 30.0, 2.0, 0.1) != []  # below the band: the spread cannot help
    assert box_trust(0.4, 4, 4, 75.0, 2.0, 0.1) != []  # implausible camera stays refused
