"""Known answers: the automatic default on rendered BBT scenes none of which were used for tuning.

Tuning used seeds 0-49 and 1000-1999; these are seeds 5000-5049, never looked at while tuning.
Issue 5's targets: median |pitch error| ≤ 1.5°, 95th percentile ≤ 4°, box-mask mIoU ≥ 0.90.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.automatic import CUT_FACTOR
from worker.pipeline.calibration.boxfit import fit_box
from worker.pipeline.calibration.masks import (
    BoxSegmenter,
    ConsensusParams,
    consensus,
    create_segmenter,
    iou,
)
from worker.pipeline.calibration.scenes import WIDE, Scene, SceneParams, render_scene
from worker.pipeline.calibration.wood import WoodColorParams, in_wood_band
from worker.pipeline.camera import camera_to_world
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)
SEEDS = range(5000, 5050)
PARAMS = SceneParams(size=(480, 270))
N_FRAMES = 4


@pytest.fixture(scope="module")
def results() -> dict[str, np.ndarray]:
    seg = create_segmenter("wood_color")
    pitch_err, roll_err, ious, conf = [], [], [], []
    for seed in SEEDS:
        scene = render_scene(seed, PARAMS, n_frames=N_FRAMES)
        frames = list(enumerate(scene.frames))
        cal = calibrate_frames(frames)
        con = consensus([seg.segment(f) for f in scene.frames], ConsensusParams())
        assert cal.pitch_deg is not None
        pitch_err.append(cal.pitch_deg - scene.camera.pitch_deg)
        roll_err.append(cal.roll_deg - scene.camera.roll_deg)
        ious.append(iou(con.box, scene.mask > 0))
        conf.append(cal.confidence)
    out = {k: np.array(v) for k, v in
           (("pitch", pitch_err), ("roll", roll_err), ("iou", ious), ("conf", conf))}  # fmt: skip
    a = np.abs(out["pitch"])
    log.warning("calibration on %d scenes: |pitch err| median %.2f p95 %.2f max %.2f; |roll err| "
                "median %.2f; box mIoU %.3f", len(a), np.median(a), np.percentile(a, 95), a.max(),
                np.median(np.abs(out["roll"])), out["iou"].mean())  # fmt: skip
    return out


def test_pitch_error(results: dict[str, np.ndarray]) -> None:
    err = np.abs(results["pitch"])
    assert len(err) >= 50
    assert np.median(err) <= 1.5
    assert np.percentile(err, 95) <= 4.0


def test_box_mask_miou(results: dict[str, np.ndarray]) -> None:
    assert results["iou"].mean() >= 0.90


def test_roll_and_confidence(results: dict[str, np.ndarray]) -> None:
    assert np.median(np.abs(results["roll"])) <= 3.0
    assert np.median(results["conf"]) >= 0.5


def test_renderer_uses_the_kinematics_convention() -> None:
    scene = render_scene(3, PARAMS)
    cam = scene.camera
    assert np.allclose(cam.rotation, camera_to_world(cam.pitch_deg, cam.roll_deg))
    # The optical axis points down by the pitch: its world y (down) component is sin(pitch).
    axis = cam.rotation @ [0, 0, 1.0]
    assert axis[1] == pytest.approx(np.sin(np.radians(cam.pitch_deg)))
    # Ground truth: front face (1) below the rest of the box (2) in the image.
    ys1, ys2 = np.nonzero(scene.mask == 1)[0], np.nonzero(scene.mask == 2)[0]
    assert ys1.mean() > ys2.mean()


def test_fit_on_the_true_mask_round_trips() -> None:
    scene = render_scene(11, PARAMS)
    fit = fit_box(scene.mask > 0)
    assert fit.pose.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=2.0)
    # Roll is less well constrained by the silhouette than pitch (it trades off against the
    # box's yaw); it is checked in aggregate in test_roll_and_confidence.


def test_box_cut_by_the_frame_lowers_confidence() -> None:
    scene = render_scene(2, PARAMS)
    whole = calibrate_frames([(0, scene.frames[0])])
    xs = np.nonzero(scene.mask)[1]
    right = int(xs.max()) - (int(xs.max()) - int(xs.min())) // 6
    cut = np.ascontiguousarray(scene.frames[0][:, :right])  # the box's right end is out of view
    cut_cal = calibrate_frames([(0, cut)])
    assert whole.details["box_cut_by_frame"] is False
    assert cut_cal.details["box_cut_by_frame"] is True
    # a box running out of the frame is fitted on fewer edges: its confidence is cut
    assert cut_cal.confidence <= CUT_FACTOR * whole.confidence + 1e-3


def test_fit_ignores_pixels_of_zero_weight() -> None:
    scene = render_scene(0, PARAMS)  # pitch 28.7°
    box = scene.mask > 0
    ys, xs = np.nonzero(box)
    notched = box.copy()
    cx = int(xs.mean())
    notched[: int(ys.min()) + (int(ys.max()) - int(ys.min())) // 2, cx - 40 : cx + 40] = False
    weight = np.ones(box.shape, np.float32)
    weight[notched != box] = 0.0  # where a hand hid the back rim in half the frames
    truth = scene.camera.pitch_deg
    plain = fit_box(notched).pose.pitch_deg - truth  # about -2.7°
    weighted = fit_box(notched, weight=weight).pose.pitch_deg - truth  # about -0.7°
    assert abs(weighted) < abs(plain) - 1.0


# ---- a box on a wooden table -----------------------------------------------------------------
# scenes.WIDE seeds 6000+: never used for tuning (0..N-1 < 1000), training (boxnet_train: 1000+,
# under 6000 scenes) or the bench's held-out set (100000+).
WOODEN_SEEDS = range(6000, 6040)


def _wooden_table_scenes(n: int) -> list[Scene]:
    params, out = dataclasses.replace(WIDE, size=(480, 270)), []
    for seed in WOODEN_SEEDS:
        scene = render_scene(seed, params, n_frames=N_FRAMES)
        if in_wood_band(scene.table_rgb, WoodColorParams()):
            out.append(scene)
        if len(out) == n:
            break
    return out


def _voted_iou(seg: BoxSegmenter, scene: Scene) -> float:
    try:
        con = consensus([seg.segment(f) for f in scene.frames], ConsensusParams())
    except CalibrationError:
        return 0.0
    return iou(con.box, scene.mask > 0)


def test_box_on_a_wooden_table_is_found_by_the_learned_mask() -> None:
    """On a wooden table the colour band takes the table with the box; the default segmenter
    then uses the learned mask, which finds the box itself (synthetic scenes)."""
    scenes = _wooden_table_scenes(6)
    colour_only = create_segmenter("wood_color", params=WoodColorParams(learned_fallback=False))
    default = create_segmenter("wood_color")
    without = [_voted_iou(colour_only, sc) for sc in scenes]
    with_net = [_voted_iou(default, sc) for sc in scenes]
    log.warning("wooden tables: voted mask IoU colour only %s, default %s",
                np.round(without, 2), np.round(with_net, 2))  # fmt: skip
    assert len(scenes) == 6
    assert np.mean(without) < 0.6
    # The bar for a box mask is IoU >= 0.9; most of these clear it, none did before.
    assert np.median(with_net) >= 0.9 and sum(i >= 0.85 for i in with_net) >= 5


def test_pitch_on_a_wooden_table_is_right_where_trusted() -> None:
    """Known answers on wooden tables (synthetic): the box is now found there, some of these
    scenes are trusted, and every trusted pitch is within the issue's 3° (95th percentile)."""
    scenes = _wooden_table_scenes(6)
    errors = []
    for scene in scenes:
        cal = calibrate_frames(list(enumerate(scene.frames)))
        if cal.trusted:
            assert cal.pitch_deg is not None
            errors.append(abs(cal.pitch_deg - scene.camera.pitch_deg))
    log.warning("wooden tables: %d of %d trusted, |pitch err| %s", len(errors), len(scenes),
                np.round(errors, 2))  # fmt: skip
    assert len(errors) >= 1  # about a third of wooden-table tuning scenes are trusted
    assert max(errors) <= 3.0
