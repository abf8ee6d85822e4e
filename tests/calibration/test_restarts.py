"""Edge-fit restarts decide low-confidence box estimates and check confident ones (``restarts``,
``automatic.box_trust``).

The rule's cases, and rendered tuning scenes (synthetic, ``scenes.WIDE`` seeds 52 and 2, 6
frames): a right fit below the confidence threshold whose restarts agree (trusted), and one
5.7° off whose restarts settle elsewhere (not trusted); and confident ones (seeds 67 and 424):
a right one whose restarts agree (trusted) and one 3.3° off whose restarts do not (refused);
and a right confident one (seed 22) whose far restart is skipped (trusted).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.automatic import (
    AUTO_TRUST_CONFIDENCE,
    CONFIDENT_RESTART_MAX_DEG,
    RESTART_COUNT,
    RESTART_MAX_DEG,
    RESTART_MAX_SHIFT_DEG,
    RESTART_MIN_CONFIDENCE,
    box_trust,
    needs_restarts,
    restart_limit,
)
from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.restarts import (
    RESTART_MAX_START_DEG,
    RESTART_OFFSETS_DEG,
    near_starts,
    pose_of,
    restart_poses,
    restart_spread,
)
from worker.pipeline.calibration.scenes import WIDE, render_scene


def test_restart_poses_move_only_the_pitch() -> None:
    start = BoxPose(30.0, 1.0, 10.0, 0.8, 320.0, 200.0, 500.0, (640, 360))
    refined = BoxPose(33.0, 1.5, 12.0, 0.9, 330.0, 190.0, 520.0, (640, 360))
    poses = restart_poses(start, refined)
    assert len(poses) == len(RESTART_OFFSETS_DEG) == 4
    for pose, (which, offset) in zip(poses, RESTART_OFFSETS_DEG, strict=True):
        base = start if which == "start" else refined
        assert pose.pitch_deg == pytest.approx(base.pitch_deg + offset)
        assert (pose.roll_deg, pose.yaw_deg, pose.u, pose.focal_px) == (
            base.roll_deg, base.yaw_deg, base.u, base.focal_px)  # fmt: skip


def test_far_restarts_are_skipped() -> None:
    """Edges that moved the pitch 5° from the silhouette's: its +6° start lies 1° from the
    estimate, its -6° start 11° away (skipped); a low-confidence estimate's (moved at most
    ``RESTART_MAX_SHIFT_DEG``) all lie within ``RESTART_MAX_START_DEG``."""
    start = BoxPose(30.0, 1.0, 10.0, 0.8, 320.0, 200.0, 500.0, (640, 360))
    moved = replace(start, pitch_deg=35.0)
    kept = near_starts(restart_poses(start, moved)[:RESTART_COUNT], 35.0, RESTART_MAX_START_DEG)
    assert [p.pitch_deg for p in kept] == [36.0]
    assert len(near_starts(restart_poses(start, moved), 35.0, RESTART_MAX_START_DEG)) == 3
    for shift in (-RESTART_MAX_SHIFT_DEG, RESTART_MAX_SHIFT_DEG):
        low = replace(start, pitch_deg=30.0 + shift)
        poses = restart_poses(start, low)[:RESTART_COUNT]
        assert near_starts(poses, low.pitch_deg, RESTART_MAX_START_DEG) == poses


def test_pose_of_reads_the_details_list() -> None:
    pose = pose_of([30.0, 1.0, 10.0, 0.8, 320.0, 200.0, 500.0], (640, 360))
    assert pose == BoxPose(30.0, 1.0, 10.0, 0.8, 320.0, 200.0, 500.0, (640, 360))


def test_restart_spread_is_the_furthest_restart() -> None:
    assert restart_spread(30.0, [30.2, 29.5, 30.9]) == pytest.approx(0.9)
    assert restart_spread(30.0, []) == float("inf")


def test_rule_cases() -> None:
    pinned, loose = RESTART_MAX_DEG - 0.5, RESTART_MAX_DEG + 0.5
    far = RESTART_MAX_SHIFT_DEG + 0.5
    assert needs_restarts(0.2, 1.0) and needs_restarts(RESTART_MIN_CONFIDENCE, -1.0)
    assert needs_restarts(0.6, 1.0) and needs_restarts(0.6, -far)  # confident: checked by them
    assert not needs_restarts(RESTART_MIN_CONFIDENCE / 2, 0.0)  # the edges say next to nothing
    assert not needs_restarts(0.2, -far)  # the edges dragged the pitch away from the silhouette
    assert box_trust(0.2, 6, 6, 30.0, 2.0, None, pinned) == []
    assert box_trust(0.2, 6, 6, 55.0, 2.0, None, pinned, 1.0) == []
    refused = box_trust(0.2, 6, 6, 30.0, 2.0, None, loose)
    assert len(refused) == 1 and f"settles up to {loose:.1f}° away" in refused[0]
    assert box_trust(0.2, 6, 6, 30.0, 2.0) != []  # not measured: not trusted
    assert box_trust(0.2, 6, 6, 30.0, 2.0, None, pinned, far) != []
    assert box_trust(0.0, 6, 6, 30.0, 2.0, None, pinned) != []
    assert box_trust(0.2, 2, 6, 30.0, 2.0, None, pinned) != []  # seen in too few frames
    assert box_trust(0.2, 6, 6, 30.0, 14.0, None, pinned) != []  # implausible roll


def test_confident_rule_cases() -> None:
    """A confident estimate stays trusted unless its restarts settle too far away."""
    sure = AUTO_TRUST_CONFIDENCE + 0.1
    near, far = CONFIDENT_RESTART_MAX_DEG - 0.5, CONFIDENT_RESTART_MAX_DEG + 0.5
    assert restart_limit(sure) == CONFIDENT_RESTART_MAX_DEG
    assert restart_limit(0.2) == RESTART_MAX_DEG
    assert box_trust(sure, 6, 6, 30.0, 2.0) == []  # not measured: its confidence decides
    assert box_trust(sure, 6, 6, 30.0, 2.0, None, near) == []
    assert box_trust(sure, 6, 6, 30.0, 2.0, None, near, RESTART_MAX_SHIFT_DEG + 1.0) == []
    refused = box_trust(sure, 6, 6, 30.0, 2.0, None, far)
    assert len(refused) == 1 and f"settles up to {far:.1f}° away" in refused[0]


def test_two_restarts_from_the_silhouette_start() -> None:
    """Every estimate runs the silhouette start ±6° only (time: the spread may have run too)."""
    assert RESTART_COUNT == 2
    assert [d for _, d in RESTART_OFFSETS_DEG[:RESTART_COUNT]] == [-6.0, 6.0]
    assert [which for which, _ in RESTART_OFFSETS_DEG[:RESTART_COUNT]] == ["start", "start"]


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "trusted"), [(52, True), (2, False)])
def test_low_confidence_fit_is_decided_by_its_restarts(seed: int, trusted: bool) -> None:
    """Seed 52 (learned mask, 37°, confidence 0.49, borderline, its single frames 3.8° apart):
    0.1° off, its two restarts within 0.1°. Seed 2 (learned mask, 21°, confidence 0.25): 5.7°
    off, its first restart 2.4° away (the same with two restarts as with four)."""
    scene = render_scene(seed, WIDE, n_frames=6)
    cal = calibrate_frames(list(enumerate(scene.frames)), "auto")
    d = cal.details
    assert cal.pitch_deg is not None and cal.confidence < AUTO_TRUST_CONFIDENCE
    # all of them run when they agree; the first one that settles too far away ends them
    pitches, count = d["restart_pitches_deg"], RESTART_COUNT
    assert len(pitches) <= count
    assert len(pitches) == count if trusted else abs(pitches[-1] - cal.pitch_deg) > RESTART_MAX_DEG
    assert cal.trusted is trusted
    assert (d["restart_spread_deg"] <= RESTART_MAX_DEG) is trusted
    error = abs(cal.pitch_deg - scene.camera.pitch_deg)
    if trusted:
        assert error < 1.0 and f"restarted {count} times, agrees within" in d["reason"]
    else:
        assert error > 3.0 and d["reason"].startswith("Not applied")


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "trusted", "count"), [(67, True, 2), (424, False, 1),
                                                        (22, True, 1)])  # fmt: skip
def test_confident_fit_is_checked_by_its_restarts(seed: int, trusted: bool, count: int) -> None:
    """Seed 67 (colour mask, confidence 1.0): 0.04° off, its two restarts within 0.1°. Seed 424
    (colour mask, 45°, confidence 1.0): 3.3° off, its first restart (7.9° out) 2.7° away. Seed
    22 (confidence 0.75): 0.1° off, the edges moved the pitch 5.4° from the silhouette's: its
    first restart would start 11.4° out (and settle 4.7° away): skipped, the second within 0.2°."""
    scene = render_scene(seed, WIDE, n_frames=6)
    cal = calibrate_frames(list(enumerate(scene.frames)), "auto")
    d = cal.details
    assert cal.pitch_deg is not None and cal.confidence >= AUTO_TRUST_CONFIDENCE
    assert len(d["restart_pitches_deg"]) == count
    assert cal.trusted is trusted
    assert (d["restart_spread_deg"] <= CONFIDENT_RESTART_MAX_DEG) is trusted
    error = abs(cal.pitch_deg - scene.camera.pitch_deg)
    assert error < 0.5 if trusted else error > 3.0
