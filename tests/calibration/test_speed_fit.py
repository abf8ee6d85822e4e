"""The box fit's fast paths give what the plain computations give (issue 11: calibration time).

The silhouette is filled only over the window its faces touch, the soft IoU is summed over that
window, the projections apply K by hand, the occlusion test runs over all faces at once, a
scouting search can be stopped and continued, the edge cost and the silhouette's polygons run
compiled (``kernels``), the point map is cast around the front face only: each is checked here
against the plain version.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.boxedges import (
    EdgeFitParams,
    _project_edges,
    chamfer,
    chamfer_numpy,
    edge_map,
)
from worker.pipeline.calibration.boxedges import edge_points as edge_points_
from worker.pipeline.calibration.boxfit import (
    BoxFitParams,
    _continue_nelder_mead,
    _nelder_mead,
    _scout,
    _Target,
    render_silhouette,
)
from worker.pipeline.camera import camera_to_world

RNG = np.random.default_rng(7)
LO = [-5.0, -30.0, -45.0, 0.5, 40.0, 20.0, 100.0]
HI = [85.0, 30.0, 45.0, 3.0, 160.0, 93.0, 300.0]


def _pose(v: np.ndarray, size: tuple[int, int] = (200, 113)) -> BoxPose:
    p, r, y, d, u, vv, f = (float(x) for x in v)
    return BoxPose(p, r, y, d, u, vv, f, size)


POSES = [_pose(RNG.uniform(LO, HI)) for _ in range(40)]


def _plain_render(pose: BoxPose, ss: int, roi: tuple[int, int, int, int]) -> np.ndarray:
    """The silhouette filled over the whole roi (the render before the window)."""
    x0, y0, x1, y1 = roi
    w, h = x1 - x0, y1 - y0
    polys = pose.face_polygons() - [x0, y0]
    if not np.isfinite(polys).all() or np.abs(polys).max() > 8 * max(w, h, 1):
        return np.zeros((h, w), np.float32)
    fine = np.zeros((h * ss, w * ss), np.uint8)
    for pts in np.round(((polys + 0.5) * ss - 0.5) * 16).astype(np.int32):
        cv2.fillPoly(fine, [pts], (255,), lineType=cv2.LINE_8, shift=4)
    out = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA) if ss > 1 else fine
    return out.astype(np.float32) / 255.0


@pytest.mark.parametrize("ss", [1, 3])
def test_windowed_render_is_the_whole_roi_render(ss: int) -> None:
    roi = (20, 10, 180, 100)
    drawn = 0
    for pose in POSES:
        fast = render_silhouette(pose, ss, roi)
        assert np.array_equal(fast, _plain_render(pose, ss, roi))
        drawn += bool(fast.any())
    assert drawn > 10  # the poses draw something, not only empty frames


def test_windowed_soft_iou_is_the_soft_iou() -> None:
    roi = (20, 10, 180, 100)
    target = _plain_render(POSES[0], 1, roi) * 0.9
    weight = RNG.uniform(0.0, 1.0, target.shape).astype(np.float32)
    from worker.pipeline.calibration.boxfit import _coverage

    for w in (None, weight):
        scored = _Target.of(target, w)
        for pose in POSES[1:]:
            a = render_silhouette(pose, 3, roi)
            ww = np.ones_like(a) if w is None else w
            union = float((np.maximum(a, target) * ww).sum())
            plain = float((np.minimum(a, target) * ww).sum()) / union if union else 0.0
            assert scored.soft_iou(*_coverage(pose, 3, roi)) == pytest.approx(plain, abs=1e-5)


def test_pose_geometry_by_hand_matches_the_matrices() -> None:
    for pose in POSES:
        assert np.allclose(pose.rotation, camera_to_world(pose.pitch_deg, pose.roll_deg))
        ray = np.linalg.solve(pose.K, [pose.u, pose.v, 1.0])
        mid = pose.distance_m * (pose.rotation @ (ray / np.linalg.norm(ray)))
        assert np.allclose(pose.box_center(), mid + np.array([0.0, 0.0425, 0.0]))
        world = RNG.normal(size=(5, 3)) + np.array([0.0, 0.0, 3.0])
        uvw = (world @ pose.rotation) @ pose.K.T
        assert np.allclose(pose.project(world), uvw[:, :2] / np.maximum(uvw[:, 2:3], 1e-6))


def _plain_hidden(cam: np.ndarray, probe: np.ndarray) -> np.ndarray:
    from worker.pipeline.calibration.boxedges import _FACES

    d = probe - cam
    hidden = np.zeros(len(probe), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for ax, val, a1, lo1, hi1, a2, lo2, hi2 in _FACES:
            t = (val - cam[ax]) / d[:, ax]
            p1, p2 = cam[a1] + t * d[:, a1], cam[a2] + t * d[:, a2]
            hidden |= (t > 0) & (t < 1) & (p1 >= lo1) & (p1 <= hi1) & (p2 >= lo2) & (p2 <= hi2)
    return hidden


def test_occlusion_over_all_faces_at_once_is_face_by_face() -> None:
    from worker.pipeline.calibration.boxedges import _hidden, _probes

    for sign in (True, False):
        probes = _probes(0.008, sign)
        for cam in RNG.normal(scale=0.6, size=(20, 3)) + np.array([0.0, 0.4, -0.6]):
            assert np.array_equal(_hidden(cam, probes), _plain_hidden(cam, probes))


def test_visible_only_projection_is_the_full_projection_subset() -> None:
    full = [BoxPose(p.pitch_deg, p.roll_deg, p.yaw_deg, p.distance_m, 960.0, 540.0,
                    1400.0, (1920, 1080)) for p in POSES[:10]]  # fmt: skip
    for pose in full:
        s = edge_points_(pose)
        px, theta, seen, edge = _project_edges(pose, 0.008, only_visible=True)
        assert np.array_equal(px[seen], s.px[s.visible])
        assert np.array_equal(theta[seen], s.theta[s.visible])
        assert np.array_equal(edge[seen], s.edge[s.visible])


def test_chamfer_flat_lookup_is_the_bilinear_lookup() -> None:
    img = np.zeros((360, 640, 3), np.uint8)
    cv2.rectangle(img, (200, 120), (440, 260), (255, 255, 255), -1)
    params = EdgeFitParams()
    emap = edge_map(img, np.ones((360, 640), bool), params)
    pose = BoxPose(30.0, 2.0, 5.0, 0.9, 320.0, 190.0, 520.0, (640, 360))
    d, _ = chamfer_numpy(pose, emap, params)
    s = edge_points_(pose)
    px, theta = s.px[s.visible] * emap.scale, s.theta[s.visible]
    b, h, w = emap.dist.shape
    x, y = np.clip(px[:, 0], 0, w - 1.001), np.clip(px[:, 1], 0, h - 1.001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = x - x0, y - y0
    k = np.floor(theta / math.pi * b).astype(int) % b
    dm = emap.dist
    ref = ((dm[k, y0, x0] * (1 - fx) + dm[k, y0, x0 + 1] * fx) * (1 - fy)
           + (dm[k, y0 + 1, x0] * (1 - fx) + dm[k, y0 + 1, x0 + 1] * fx) * fy)  # fmt: skip
    ref = np.minimum(ref, params.truncate_px)
    out = ~((px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h))
    ref[out] = params.truncate_px
    assert np.array_equal(d, ref)
    assert np.allclose(chamfer(pose, emap, params)[0], ref, rtol=0, atol=1e-9)


def test_compiled_chamfer_is_the_numpy_chamfer() -> None:
    """The compiled kernel (``kernels``) sees the same samples, in the same order, at the
    same distances (to rounding), whatever the pose: in view, cut by the image, behind."""
    from worker.pipeline.calibration import kernels

    assert kernels.compiled() is not None  # numba comes with umap-learn
    img = np.zeros((360, 640, 3), np.uint8)
    cv2.rectangle(img, (200, 120), (440, 260), (255, 255, 255), -1)
    cv2.line(img, (100, 300), (560, 80), (128, 128, 128), 2)
    params = EdgeFitParams()
    emap = edge_map(img, np.ones((360, 640), bool), params)
    seen = 0
    for v in RNG.uniform(LO, HI, size=(200, 7)):
        pose = _pose(v * [1, 1, 1, 1, 3.2, 3.2, 3.2], (640, 360))
        for tau in (None, 15.0):
            d, inner = chamfer(pose, emap, params, tau)
            ref, ref_inner = chamfer_numpy(pose, emap, params, tau)
            assert np.array_equal(inner, ref_inner)
            assert np.allclose(d, ref, rtol=0, atol=1e-9)
            seen += int((d < params.truncate_px).sum())
    assert seen > 100  # some samples fall near an edge, not all at the truncation


def _bowl(x: np.ndarray) -> float:
    return float(np.sum((x - np.arange(len(x))) ** 2 * (1 + np.arange(len(x)))) + np.sin(x[0]))


def test_a_continued_search_is_one_longer_search() -> None:
    x0, step = np.zeros(4), np.full(4, 0.5)
    whole = _nelder_mead(_bowl, x0, step, 60, 1e-9, 1e-12)
    half = _nelder_mead(_bowl, x0, step, 25, 1e-9, 1e-12)
    calls = []

    def counted(x: np.ndarray) -> float:
        calls.append(1)
        return _bowl(x)

    more = _continue_nelder_mead(counted, half, 35, 1e-9, 1e-12)
    assert np.array_equal(more.x, whole.x) and more.fun == whole.fun
    assert more.nit == whole.nit
    assert len(calls) <= whole.nfev - half.nfev  # the simplex's costs were not recomputed


def test_scouting_keeps_the_best_of_the_continued_searches() -> None:
    starts = [np.full(4, v) for v in (-3.0, 0.0, 2.0, 5.0)]
    step = np.full(4, 0.5)
    plain = sorted((_nelder_mead(_bowl, s, step, 80, 1e-3, 1e-5) for s in starts),
                   key=lambda r: float(r.fun))  # fmt: skip
    same = _scout(_bowl, starts, step, BoxFitParams(scout_iter=80, scout_first_iter=80))
    assert [float(r.fun) for r in same] == [float(r.fun) for r in plain]
    staged = BoxFitParams(scout_iter=80, scout_first_iter=30, scout_keep=4)
    assert [float(r.fun) for r in _scout(_bowl, starts, step, staged)] == pytest.approx(
        [float(r.fun) for r in plain], abs=1e-4
    )
    pruned = _scout(_bowl, starts, step, BoxFitParams(scout_iter=80, scout_first_iter=30,
                                                       scout_keep=1))  # fmt: skip
    assert len(pruned) == 4 and pruned[0].nit > pruned[1].nit


def test_compiled_coverage_is_the_numpy_coverage(monkeypatch: pytest.MonkeyPatch) -> None:
    """The silhouette's polygons computed compiled (``kernels.face_quads``) fill the very same
    pixels, whatever the pose: in view, cut by the roi, behind or beside the camera."""
    from worker.pipeline.calibration import boxfit, kernels

    jit = kernels.compiled()
    assert jit is not None
    roi = (10, 5, 190, 110)
    odd = [_pose([30.0, 0.0, 0.0, d, u, 56.0, 170.0]) for d in (0.05, 0.2) for u in (100.0, -900.0)]
    poses = POSES + odd + [_pose(v) for v in RNG.uniform(LO, HI, size=(300, 7))]
    fast = [(ss, boxfit._coverage(p, ss, roi)) for p in poses for ss in (1, 3)]
    monkeypatch.setattr(kernels, "compiled", lambda: None)  # the numpy version
    drawn = 0
    for (ss, (cover, bx, by)), pose in zip(fast, [p for p in poses for _ in (1, 3)], strict=True):
        ref, rx, ry = boxfit._coverage(pose, ss, roi)
        assert (bx, by) == (rx, ry) and np.array_equal(cover, ref)
        drawn += cover.size > 0
    assert 100 < drawn < len(fast)  # most poses draw something, the odd ones nothing


@pytest.mark.parametrize("classes", [3, 2])
def test_point_map_casts_only_the_front_window(classes: int) -> None:
    """The point map is cast over a window around the front face only; the front face and the
    pitch read from it are those of the whole box's cast (a 3-class mask gives the front face;
    a box-only one, as the colour and learned masks, takes the fitted model's)."""
    from worker.pipeline.calibration import pointmap
    from worker.pipeline.calibration.masks import FRONT, REST
    from worker.pipeline.calibration.normals import estimate_pitch
    from worker.pipeline.calibration.pointmap import BoxGeometryPointMap, raycast

    for pose in (BoxPose(33.0, 3.0, 6.0, 0.8, 330.0, 200.0, 480.0, (640, 360)),
                 BoxPose(12.0, -4.0, -20.0, 0.6, 300.0, 230.0, 430.0, (640, 360)),
                 BoxPose(55.0, 1.0, 15.0, 1.1, 340.0, 170.0, 520.0, (640, 360))):  # fmt: skip
        _, mask = raycast(pose)
        if classes == 2:
            mask = np.where(mask > 0, REST, 0).astype(np.uint8)
        cast: list[tuple[BoxPose, tuple[int, int, int, int]]] = []

        def recorded(p: BoxPose, roi: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
            cast.append((p, roi))  # noqa: B023 - called within this iteration only
            return raycast(p, roi)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(pointmap, "raycast", recorded)
            pm = BoxGeometryPointMap(edges=None).point_map(np.zeros((360, 640, 3), np.uint8), mask)
        ((fitted, roi),) = cast
        whole, model = raycast(fitted)
        front = mask == FRONT if classes == 3 else (model == FRONT) & (mask > 0)
        assert front.any() and np.array_equal(pm.front, front)
        roll = fitted.roll_deg
        assert estimate_pitch(pm.points, pm.front, roll) == estimate_pitch(whole, front, roll)
        x0, y0, x1, y1 = roi
        ys, xs = np.nonzero(mask)
        assert (x1 - x0) * (y1 - y0) < 0.75 * (np.ptp(xs) + 9) * (np.ptp(ys) + 9)  # not the box's


def test_warm_up_compiles_both_kernels() -> None:
    """What a worker runs when it starts leaves both loops compiled for the fits' types."""
    from worker.pipeline.calibration import kernels

    kernels.warm_up()
    jit = kernels.compiled()
    assert jit is not None
    assert jit.chamfer_samples.signatures and jit.face_quads.signatures
