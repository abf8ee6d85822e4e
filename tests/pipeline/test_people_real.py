"""The patient found and followed on composites of real footage (issue 10).

The clip: two real people side by side on a 960×540 canvas, both central, cut out of
../shared/media/upper_body_thumbs_up_720p.mp4 with selfie segmentation. The patient (right, a
little larger and more central) raises her right hand; the second person, mirrored and drawn in
front, raises hers right beside it, across the patient's tested-hand square. Where each person
and hand really is comes from the patient pasted alone the same way: the composite's patient
is at those positions, the second person at ``Placement`` mapped positions (known answers).
Composite B puts the second person nearer, behind the patient, her raised hand passing just
above the patient's and then onto it (the bench's tuned composite B).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.pipeline import people_clips as pc
from worker.pipeline import analysis, video
from worker.pipeline.analyze_file import analyze_file
from worker.pipeline.camera import Calibration
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence
from worker.pipeline.pose.mediapipe_backend import HELD

pytestmark = pytest.mark.slow

FPS = 15.0
SHIFT = 7  # the second person's clip runs this many frames ahead of the patient's
PATIENT = pc.Placement(0.55, (128, 120), False, 1280)
OTHER = pc.Placement(0.5, (-150, 150), True, 1280)
OTHER_B, SHIFT_B = pc.Placement(0.5, (-90, 150), True, 1280), 10
PARAMS = analysis.AnalysisParams(video=video.VideoParams(fps=FPS, min_duration_s=1.0))


@pytest.fixture(scope="module")
def clips(media_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    src = pc.read_frames(media_dir / "upper_body_thumbs_up_720p.mp4", FPS, 3.0, 1.0)
    other = src[SHIFT:] + src[:SHIFT]
    d = tmp_path_factory.mktemp("people")
    return {
        "alone": pc.write(d / "alone.mp4", pc.composite(src, None, (960, 540), PATIENT), FPS),
        "two": pc.write(d / "two.mp4", pc.composite(src, other, (960, 540), PATIENT, OTHER), FPS),
        "B": pc.write(d / "b.mp4", pc.composite(src, src[SHIFT_B:] + src[:SHIFT_B], (960, 540),
                                                PATIENT, OTHER_B, other_in_front=False), FPS),
    }  # fmt: skip


@pytest.fixture(scope="module")
def alone(clips: dict[str, Path]) -> analysis.Analysis:
    return analysis.analyze(clips["alone"], "right", PARAMS)


def shoulders(pose_body: np.ndarray) -> np.ndarray:
    return 0.5 * (
        pose_body[:, BODY_INDEX["left_shoulder"]] + pose_body[:, BODY_INDEX["right_shoulder"]]
    )


def test_patient_is_followed_and_the_hand_is_hers(
    clips: dict[str, Path], alone: analysis.Analysis, tmp_path: Path
) -> None:
    out = tmp_path / "two.bbt"
    two = analyze_file(clips["two"], "right", out, PARAMS, given=Calibration(None))
    assert two.people is not None and len(two.people.tracks) == 2
    patient = two.people.tracks[two.people.patient or 0].last()
    assert abs(patient.centre[0] - PATIENT.map(np.array([640.0, 0.0]))[0]) < 80  # the right one
    # Shoulders: on the patient (where she is alone) in >= 95 % of the frames with a body.
    has_body, on_patient = on_her_shoulders(two.pose.body_image, alone)
    assert has_body > 0.9
    assert on_patient >= 0.95, on_patient
    # The hand: nearer the patient's own hand than the second person's, in >= 90 % of frames.
    assert hers(two.pose.hand_image, alone, OTHER, SHIFT) >= 0.9
    # What was written: people.json with both people and the choice, and summary's block.
    data = json.loads((out / "people.json").read_text())
    assert len(data["people"]) == 2 and sum(p["patient"] for p in data["people"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["people"]["count"] == 2 and summary["people"]["rule"] == "frontal_central_largest"
    )
    # She was pasted 280 px nearer the middle than the other on every frame: centrality decided,
    # on every sampled frame.
    assert summary["people"]["decided_by"] == "central" and summary["people"]["wins"] == 1.0
    assert any("2 people in view" in w for w in summary["warnings"])


def shoulder_width(alone: analysis.Analysis) -> float:
    body = alone.pose.body_image
    return float(np.nanmedian(np.linalg.norm(body[:, 0] - body[:, 1], axis=1)))


def on_her_shoulders(body_image: np.ndarray, alone: analysis.Analysis) -> tuple[float, float]:
    """(share of frames with a body here and where she is alone, share of those whose shoulder
    midpoint, ``body_image`` (T, 8, 2) px, is within 0.25 shoulder widths of hers)."""
    got, truth = shoulders(body_image), shoulders(alone.pose.body_image)
    has_body = np.isfinite(got).all(axis=1) & np.isfinite(truth).all(axis=1)
    near = np.linalg.norm(got - truth, axis=1)[has_body] < 0.25 * shoulder_width(alone)
    return float(has_body.mean()), float(near.mean())


def hers(
    hand_image: np.ndarray, alone: analysis.Analysis, other: pc.Placement, shift: int
) -> float:
    """Fraction of frames whose tracked hand (``hand_image`` (T, 21, 2) px) is the patient's:
    its wrist nearer her own hand's (where she was pasted alone) than the second person's
    (her source hand mapped through ``other``, ``shift`` frames ahead), and within 0.35
    shoulder widths of hers; over the frames where both hands are seen at least 0.1 shoulder
    widths apart (on each other, a position cannot tell whose it is)."""
    n, sw = len(hand_image), shoulder_width(alone)
    mine = alone.pose.hand_image[:n, 0]
    src = PATIENT.unmap(alone.pose.hand_image[:, 0])
    theirs = other.map(src[(np.arange(n) + shift) % len(src)])
    hand = hand_image[:, 0]
    both = np.isfinite(hand).all(1) & np.isfinite(mine).all(1) & np.isfinite(theirs).all(1)
    assert both.mean() > 0.7
    both &= np.linalg.norm(mine - theirs, axis=1) >= 0.1 * sw
    d_mine = np.linalg.norm(hand - mine, axis=1)[both]
    d_theirs = np.linalg.norm(hand - theirs, axis=1)[both]
    return float(((d_mine < d_theirs) & (d_mine < 0.35 * sw)).mean())


def test_the_hand_stays_hers_when_the_pose_wrist_jumps_to_the_other_hand(
    clips: dict[str, Path], alone: analysis.Analysis
) -> None:
    # Composite B: for about half a second Pose puts the patient's wrist on the second
    # person's raised hand just above hers; the hand track must stay on her own hand.
    face = PATIENT.map(np.array([610.0, 330.0]))
    two = analysis.analyze(clips["B"], "right", PARAMS.__class__(
        video=PARAMS.video, person_at=(float(face[0]), float(face[1]))))  # fmt: skip
    sw = shoulder_width(alone)
    pose_wrist = two.pose.body_image[:, BODY_INDEX["right_wrist"]]
    truth = alone.pose.body_image[: len(two.pose), BODY_INDEX["right_wrist"]]
    # The situation is the one described: the pose wrist was off her wrist on some frames.
    assert (np.linalg.norm(pose_wrist - truth, axis=1) > 0.5 * sw).sum() >= 3
    assert on_her_shoulders(two.pose.body_image, alone)[1] >= 0.95
    assert hers(two.pose.hand_image, alone, OTHER_B, SHIFT_B) >= 0.9
    # Where the hand was kept only by its track, the pose's arm is on the other hand: the
    # frame says so and is not valid.
    held = np.array([n == HELD for n in two.pose.notes])
    assert held.any() and not two.angles.valid[held].any()


def test_choosing_the_other_person_follows_her(
    clips: dict[str, Path], alone: analysis.Analysis
) -> None:
    # --person-at a point on the second person's face: her shoulders are measured instead.
    face = OTHER.map(np.array([610.0, 330.0]))
    # She is mirrored: her raised hand is a left hand to the model.
    other = analysis.analyze(clips["two"], "left", PARAMS.__class__(
        video=PARAMS.video, person_at=(float(face[0]), float(face[1]))))  # fmt: skip
    assert other.people is not None and other.people.rule == "chosen_by_user"
    got = shoulders(other.pose.body_image)
    truth = OTHER.map(PATIENT.unmap(shoulders(alone.pose.body_image)))
    n = len(got)
    truth = truth[(np.arange(n) + SHIFT) % len(truth)]
    ok = np.isfinite(got).all(axis=1) & np.isfinite(truth).all(axis=1)
    assert ok.mean() > 0.8
    assert (np.linalg.norm(got - truth, axis=1)[ok] < 80).mean() >= 0.9


def test_two_alike_people_are_an_unclear_choice(media_dir: Path, tmp_path: Path) -> None:
    # The same real person twice, both facing the camera, sizes 0.5 and 0.48, one a little more
    # central: nothing in view tells the patient apart, so the choice must be flagged. (The
    # bench's held-out composite C; nothing was tuned on it.)
    from worker.pipeline.pose import follow

    src = pc.read_frames(media_dir / "upper_body_thumbs_up_720p.mp4", FPS, 3.0, 1.0)
    at_a, at_b = (
        pc.Placement(0.5, (-40, 170), False, 1280),
        pc.Placement(0.48, (330, 160), False, 1280),
    )
    frames = pc.composite(src, src[12:] + src[:12], (960, 540), at_a, at_b)
    path = pc.write(tmp_path / "alike.mp4", frames, FPS)
    info = video.probe(path, PARAMS.video)
    found = follow.find_people(path, info, PARAMS.video, 1280, 6, Calibration(None))
    assert found is not None and len(found.tracks) == 2
    assert found.rule == "frontal_central_largest" and found.margin < 0.25
    assert any("not a clear choice" in w for w in follow.people_warnings(found, _empty()))


def _empty() -> PoseSequence:
    """A one-frame pose sequence (only the people warnings are read)."""
    from worker.pipeline.pose.base import PoseFrame

    return PoseSequence.stack([(0.0, PoseFrame.empty(""))], "right", "test", (960, 540))
