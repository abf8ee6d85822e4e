"""The per-frame pitch spread that decides borderline box estimates (``spread``, ``box_trust``)."""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline.calibration import spread
from worker.pipeline.calibration.automatic import BOX_MAX_SPREAD_DEG, box_trust, needs_spread
from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.pointmap import raycast
from worker.pipeline.calibration.spread import (
    fit_order,
    frame_pitch,
    frame_pitch_spread,
    spread_frames,
)


def _model_mask(pitch_deg: float, u: float = 320.0) -> np.ndarray:
    """(360, 640) 3-class mask of the box model seen by a camera of this pitch (synthetic)."""
    pose = BoxPose(pitch_deg, 2.0, 8.0, 0.9, u, 190.0, 500.0, (640, 360))
    return raycast(pose)[1]


def _tagged(pitches: list[float]) -> list[np.ndarray]:
    """(4, 4) masks whose every pixel is their frame's index (for a stand-in single-frame fit)."""
    return [np.full((4, 4), k, np.uint8) for k in range(len(pitches))]


@pytest.fixture
def fitted(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Stand-in single-frame fit (``spread.frame_pitch``): frame k's mask gives PITCHES[k];
    the returned list records which frames were fitted, in order."""
    calls: list[int] = []

    def fake(mask: np.ndarray) -> float:
        calls.append(int(mask[0, 0]))
        return PITCHES[int(mask[0, 0])]

    monkeypatch.setattr(spread, "frame_pitch", fake)
    return calls


PITCHES = [30.0, 30.4, 29.8, 36.0, 30.2]


def test_spread_frames_are_evenly_spread_over_the_kept_ones() -> None:
    kept = np.array([True, False, True, True, True, True, False])
    assert spread_frames(kept, 4) == [0, 2, 4, 5]
    assert spread_frames(kept, 10) == [0, 2, 3, 4, 5]
    assert spread_frames(np.zeros(3, bool), 4) == []


def test_frames_furthest_apart_are_fitted_first() -> None:
    assert fit_order([0, 2, 4, 5]) == [0, 5, 2, 4]
    assert fit_order([3, 7]) == [3, 7]
    assert fit_order([]) == []


def test_spread_stops_once_over_the_limit(fitted: list[int]) -> None:
    masks, kept = _tagged(PITCHES), np.ones(len(PITCHES), bool)
    # frames 0, 1, 3, 4 are spread out; fitted 0, 4 (0.2°), then 1 (0.4°), then 3 (6.0°)
    spread_deg, pitches = frame_pitch_spread(masks, kept, (4, 4), n=4)
    assert fitted == [0, 4, 1, 3]
    assert pitches == [30.0, 30.2, 30.4, 36.0]
    assert spread_deg == pytest.approx(6.0)
    fitted.clear()
    # the far frame is the last one: over the limit after the first two fits, not steady
    later = [0, 1, 2, 3]
    spread_deg, pitches = frame_pitch_spread([masks[k] for k in later], kept[:4], (4, 4))
    assert fitted == [0, 3] and spread_deg == pytest.approx(6.0)
    assert spread_deg > BOX_MAX_SPREAD_DEG
    fitted.clear()
    # no limit: every frame is fitted, the spread is the full range
    spread_deg, pitches = frame_pitch_spread(masks, kept, (4, 4), n=5, stop_above_deg=None)
    assert sorted(fitted) == [0, 1, 2, 3, 4] and spread_deg == pytest.approx(6.2)


def test_steady_frames_are_all_fitted(fitted: list[int]) -> None:
    steady = [0, 1, 2, 4]  # within 0.6° of each other
    masks = [_tagged(PITCHES)[k] for k in steady]
    spread_deg, _ = frame_pitch_spread(masks, np.ones(4, bool), (4, 4))
    assert sorted(fitted) == steady and spread_deg == pytest.approx(0.6)


def test_mismatched_masks_and_flags_are_refused() -> None:
    with pytest.raises(ValueError, match="kept flags"):
        frame_pitch_spread([np.zeros((4, 4), np.uint8)], np.ones(2, bool), (4, 4))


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


def test_frames_of_one_box_pose_are_steady() -> None:
    """Rendered masks of one known pose (30° down), the box a few pixels apart on each frame
    (synthetic): the single-frame fits agree, and the spread is well under the limit."""
    frames = [_model_mask(30.0, u) for u in (316.0, 320.0, 324.0)]
    small = [np.ascontiguousarray(m[::2, ::2]) for m in frames]
    spread_deg, pitches = frame_pitch_spread(small, np.ones(3, bool), (640, 360))
    assert len(pitches) == 3
    assert all(abs(p - 30.0) < 1.5 for p in pitches)
    assert spread_deg <= BOX_MAX_SPREAD_DEG


def test_frames_of_two_pitches_are_not_steady() -> None:
    """Half the frames rendered at 20°, half at 35° (synthetic): not steady, and it shows
    after the first and the last frame's fits."""
    a, b = _model_mask(20.0), _model_mask(35.0)
    small = [np.ascontiguousarray(m[::2, ::2]) for m in (a, a, b, b)]
    spread_deg, pitches = frame_pitch_spread(small, np.ones(4, bool), (640, 360))
    assert len(pitches) == 2  # stopped early
    assert spread_deg > BOX_MAX_SPREAD_DEG and abs(spread_deg - 15.0) < 3.0


def test_borderline_box_is_trusted_only_when_single_frames_agree() -> None:
    assert needs_spread(0.4) and not needs_spread(0.2) and not needs_spread(0.6)
    assert box_trust(0.4, 4, 4, 30.0, 2.0, BOX_MAX_SPREAD_DEG - 0.5) == []
    wide = box_trust(0.4, 4, 4, 30.0, 2.0, BOX_MAX_SPREAD_DEG + 0.5)
    assert len(wide) == 1 and "differ by 2.0°" in wide[0]
    assert box_trust(0.4, 4, 4, 30.0, 2.0) != []  # not measured: not trusted
    assert box_trust(0.2, 4, 4, 30.0, 2.0, 0.1) != []  # below the band: the spread cannot help
    assert box_trust(0.4, 4, 4, 75.0, 2.0, 0.1) != []  # implausible camera stays refused
