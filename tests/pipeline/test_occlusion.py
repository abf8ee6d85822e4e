"""Hands through occlusion (issue 10): real clips with occluders pasted over the hand.

The seated reach-to-grasp clip of ../shared/media (a real man reaching for a cube) gets a dark
band over the forearm just above the wrist, like a brace, and a block over the grasp, placed
each frame where the clean clip's analysis saw the wrist and hand. The fingers stay in view:
that is checked, not assumed (``people_clips.fingers_seen`` on where each rectangle was pasted
and the clean hand's keypoints), and the fractions are over the frames the clean clip measures
with every finger in view ("seen"). "Before" is the previous hand search (one hand tracked in
a square on the pose wrist, no re-acquisition, no following of the hand, whole frame), "after"
the default.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.pipeline import people_clips as pc
from worker.pipeline import analysis, video
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence

pytestmark = pytest.mark.slow

FPS = 10.0
VIDEO = video.VideoParams(fps=FPS, min_duration_s=1.0)
AFTER = analysis.AnalysisParams(video=VIDEO)
BEFORE = analysis.AnalysisParams(
    video=VIDEO,
    people=False,
    max_hand_gap_frames=0,
    backend_options=(("follow_hand", False), ("max_num_hands", 1), ("reacquire", False),
                     ("widen_lost", 1.0)),
)  # fmt: skip


def tracked(pose: PoseSequence) -> np.ndarray:
    """(T,) the tested hand measured and the arm seen (what the pose stage decides; the
    kinematics stage may still refuse a frame for its own reasons)."""
    arm = [BODY_INDEX[f"{pose.hand}_{j}"] for j in ("shoulder", "elbow", "wrist")]
    return (pose.hand_score >= 0.5) & (pose.body_visibility[:, arm] >= 0.5).all(axis=1)


@pytest.fixture(scope="module")
def clips(media_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    import cv2

    src = pc.read_frames(media_dir / "seated_reach_grasp_cube_aruco.mp4", FPS, 5.5)
    frames = [cv2.resize(f, (520, 476), interpolation=cv2.INTER_CUBIC) for f in src]
    d = tmp_path_factory.mktemp("occlusion")
    clean_path = pc.write(d / "clean.mp4", frames, FPS)
    clean = analysis.analyze(clean_path, "right", AFTER)
    hand = pc.nearest_filled(clean.pose.hand_image)
    at = {name: spec for name, spec in pc.occluders(clean.pose).items() if name != "bar"}
    out: dict[str, object] = {"clean": clean}
    for name, (centres, along, length, width, colour) in at.items():
        occluded = pc.band(frames, centres, along, length, width, colour)
        out[name] = pc.write(d / f"{name}.mp4", occluded, FPS)
        covered = pc.under(pc.band_quads(centres, along, length, width), hand)
        out[f"{name} seen"] = pc.fingers_seen(covered) & clean.angles.valid
    return out


def test_brace_over_the_wrist(clips: dict[str, object]) -> None:
    clean = clips["clean"]
    assert isinstance(clean, analysis.Analysis)
    before = analysis.analyze(clips["brace"], "right", BEFORE)  # type: ignore[arg-type]
    after = analysis.analyze(clips["brace"], "right", AFTER)  # type: ignore[arg-type]
    seen = clips["brace seen"]
    assert isinstance(seen, np.ndarray)
    assert tracked(clean.pose).mean() > 0.9
    # Over the forearm: every finger in view wherever the clean clip measures.
    assert seen.sum() == clean.angles.valid.sum() > 0.8 * len(seen)
    assert tracked(after.pose)[seen].mean() >= 0.9
    assert tracked(after.pose).mean() >= tracked(before.pose).mean()
    both = after.angles.valid & clean.angles.valid
    assert both.sum() > 0.5 * len(both)
    diff = np.abs(after.angles.values[both] - clean.angles.values[both])
    assert np.median(diff) <= 3.0
    # Bridged frames are marked and never counted.
    bridged = np.array([n.startswith("hand interpolated") for n in after.pose.notes])
    assert not (after.angles.valid & bridged).any()


def test_block_in_the_grasp(clips: dict[str, object]) -> None:
    before = analysis.analyze(clips["block"], "right", BEFORE)  # type: ignore[arg-type]
    after = analysis.analyze(clips["block"], "right", AFTER)  # type: ignore[arg-type]
    seen = clips["block seen"]
    assert isinstance(seen, np.ndarray) and seen.mean() > 0.8
    assert tracked(after.pose)[seen].mean() >= 0.9
    assert after.angles.valid[seen].mean() >= 0.9  # the target, met here
    assert tracked(after.pose).mean() > tracked(before.pose).mean() + 0.05
