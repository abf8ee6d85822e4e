"""Edge refinement of the box fit (``boxedges``), on rendered scenes (synthetic) of known pitch."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.boxedges import (
    EDGE_NAMES,
    EdgeFitParams,
    edge_map,
    edge_points,
    refine_with_edges,
)
from worker.pipeline.calibration.boxfit import BoxFit, BoxFitParams, fit_box, render_silhouette
from worker.pipeline.calibration.frames import still_image
from worker.pipeline.calibration.pointmap import BoxGeometryPointMap, raycast
from worker.pipeline.calibration.scenes import Scene, SceneParams, render_scene

POSE = BoxPose(30.0, 2.0, 5.0, 0.8, 330.0, 200.0, 480.0, (640, 360))


def seen(pose: BoxPose, name: str) -> float:
    """Fraction of the samples of one named edge that the camera sees."""
    s = edge_points(pose)
    return float(s.visible[s.edge == EDGE_NAMES.index(name)].mean())


def line_drawing(pose: BoxPose) -> np.ndarray:
    """(H, W, 3) uint8: the pose's visible model edges drawn white on black."""
    w, h = pose.size
    img = np.zeros((h, w, 3), np.uint8)
    s = edge_points(pose, 0.004)
    for k in range(len(EDGE_NAMES)):
        pts = s.px[(s.edge == k) & s.visible]
        if len(pts) > 1:
            cv2.polylines(img, [np.round(pts).astype(np.int32)], False, (255, 255, 255), 1)
    return img


def test_visibility_from_a_camera_in_front_and_above() -> None:
    for name in ("front rim", "front bottom", "back rim", "floor - back wall", "partition top"):
        assert seen(POSE, name) > 0.9, name
    # hidden by the front wall, or on the far side of an outer wall
    for name in ("floor - front wall", "back-left corner (outside)", "back-right corner (outside)",
                 "left bottom (outside)"):  # fmt: skip
        assert seen(POSE, name) == 0.0, name


def test_edge_directions_in_the_image() -> None:
    level = BoxPose(30.0, 0.0, 0.0, 0.8, 319.5, 180.0, 480.0, (640, 360))
    s = edge_points(level)
    rim = s.theta[s.edge == EDGE_NAMES.index("front rim")]
    left = s.theta[s.edge == EDGE_NAMES.index("front-left corner")]
    right = s.theta[s.edge == EDGE_NAMES.index("front-right corner")]
    assert np.allclose(np.minimum(rim, math.pi - rim), 0.0, atol=0.02)  # horizontal
    # the verticals lean in mirror image (they converge below: the camera looks down)
    assert np.allclose(left + right, math.pi, atol=0.01)
    assert np.all(np.abs(left - math.pi / 2) < math.radians(20))
    assert np.all(np.abs(left - math.pi / 2) > math.radians(3))


def test_chamfer_is_small_at_the_drawn_pose_only() -> None:
    from worker.pipeline.calibration.boxedges import edge_evidence

    img = line_drawing(POSE)
    params = EdgeFitParams()
    emap = edge_map(img, render_silhouette(POSE, 1) > 0.5, params)
    at, support, _ = edge_evidence(POSE, emap, params)
    off = BoxPose(35.0, *[getattr(POSE, k) for k in ("roll_deg", "yaw_deg", "distance_m", "u",
                                                     "v", "focal_px", "size")])  # fmt: skip
    away, support_away, _ = edge_evidence(off, emap, params)
    assert at < 1.0 and support > 0.9
    assert away > 2.0 and support_away < 0.5  # 5° off


def test_refinement_recovers_the_drawn_pose() -> None:
    """From a start 4° off in pitch (and focal 8 % off), the lines pull the pose back (to
    about 0.7°: on a 640-pixel image pitch still trades a little against focal length)."""
    mask = render_silhouette(POSE, 2) > 0.5
    start = BoxPose(34.0, 2.0, 5.0, 0.8, 330.0, 200.0, 520.0, (640, 360))
    ef = refine_with_edges(line_drawing(POSE), mask, start)
    assert ef.pose.pitch_deg == pytest.approx(30.0, abs=1.0)
    assert ef.support > 0.8


# A rendered scene (synthetic, pitch set to 48°) whose silhouette fits a wrong pitch: about
# -3.4° from the true mask; the edges bring it to about +0.7°.
PITCH = 48.0


@pytest.fixture(scope="module")
def steep_scene() -> Scene:
    return render_scene(2, SceneParams(pitch_deg=(PITCH, PITCH), occluders=False))


def test_silhouette_alone_is_off_on_the_steep_scene(steep_scene: Scene) -> None:
    assert abs(fit_box(steep_scene.mask > 0).pose.pitch_deg - PITCH) > 3.0


@pytest.mark.parametrize("edges", [EdgeFitParams(), None], ids=["edges", "silhouette-only"])
def test_point_map_pitch_with_edges(steep_scene: Scene, edges: EdgeFitParams | None) -> None:
    """The default source refines on edges (within 1.5°); switched off, it is > 3° off."""
    pm = BoxGeometryPointMap(edges=edges).point_map(steep_scene.frames[0], steep_scene.mask)
    err = abs(pm.details["fit_pitch_deg"] - PITCH)
    if edges is None:
        assert err > 3.0
        assert "edge_support" not in pm.details
    else:
        assert err <= 1.5
        assert pm.details["edge_support"] > 0.3
        assert abs(pm.details["silhouette_pitch_deg"] - PITCH) > 3.0


def test_still_image_removes_a_moving_hand() -> None:
    base = np.full((90, 160, 3), 120, np.uint8)
    frames = []
    for k in range(5):
        f = base.copy()
        f[20:40, 10 + 30 * k : 30 + 30 * k] = 255  # the "hand", somewhere else in each frame
        frames.append(f)
    still = still_image(frames, 80)
    assert still.shape == (45, 80, 3)
    assert np.all(still == 120)
    with pytest.raises(ValueError):
        still_image([], 80)


def test_confidence_rests_on_edge_support_when_refined() -> None:
    from worker.pipeline.calibration.automatic import box_confidence

    def conf(support: float | None, tolerance: float = 99.0) -> float:
        return box_confidence(1.0, 1.0, False, 0.2, tolerance, support)

    assert conf(None) == 0.0  # silhouette only: a loose pitch profile means no confidence
    assert conf(0.6) == 1.0  # refined: the edges decide, the silhouette's profile does not
    assert conf(0.45) == pytest.approx(0.5)
    assert conf(0.3) == 0.0


def test_edges_start_from_a_rough_silhouette_fit(
    steep_scene: Scene, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Refined on edges, the silhouette fit runs with the cheap start settings (no restarts,
    no pitch profile): the edges do the fine work, at a fraction of the time."""
    from worker.pipeline.calibration import pointmap

    seen_params: list[BoxFitParams] = []

    def spy(mask: np.ndarray, params: BoxFitParams, weight: np.ndarray | None) -> BoxFit:
        seen_params.append(params)
        return fit_box(mask, params, weight)

    monkeypatch.setattr(pointmap, "fit_box", spy)
    edges = EdgeFitParams(start_max_iter=123, start_restarts=0)
    pm = BoxGeometryPointMap(edges=edges).point_map(steep_scene.frames[0], steep_scene.mask)
    (used,) = seen_params
    assert (used.max_iter, used.restarts, used.profile_iter) == (123, 0, 0)
    assert abs(pm.details["fit_pitch_deg"] - PITCH) <= 1.5
    BoxGeometryPointMap(edges=None).point_map(steep_scene.frames[0], steep_scene.mask)
    assert seen_params[1] == BoxFitParams()  # silhouette only: the full fit


def test_raycast_points_are_float32_and_nan_off_the_box() -> None:
    points, mask = raycast(POSE)
    assert points.dtype == np.float32 and points.shape == (360, 640, 3)
    assert np.isnan(points[mask == 0]).all() and np.isfinite(points[mask > 0]).all()
