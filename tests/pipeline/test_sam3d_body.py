"""SAM 3D Body backend glue: MHR-70 mapping, patient choice, and clear errors (no GPU needed).

The upstream model is replaced by a fake estimator whose ``process_one_image`` returns known
MHR-70 keypoints built from a synthetic skeleton with chosen joint angles.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.kinematics import ANGLE_NAMES, compute_angles
from worker.pipeline.pose.base import (
    BODY_JOINTS,
    PoseSequence,
    available_backends,
    create_estimator,
)
from worker.pipeline.pose.sam3d_body import SAM3DBodyPoseEstimator, mhr70_to_frame

W, H = 1280, 720
FOCAL = float(np.hypot(W, H))  # upstream's default focal length

# DESIGN §6, written out independently of the module under test.
MHR_OF_BODY = {
    "left_shoulder": 5, "right_shoulder": 6, "left_elbow": 7, "right_elbow": 8,
    "left_wrist": 62, "right_wrist": 41, "left_hip": 9, "right_hip": 10,
}  # fmt: skip
MHR_OF_HAND = {
    "right": [41, 24, 23, 22, 21, 28, 27, 26, 25, 32, 31, 30, 29, 36, 35, 34, 33, 40, 39, 38, 37],
    "left": [62, 45, 44, 43, 42, 49, 48, 47, 46, 53, 52, 51, 50, 57, 56, 55, 54, 61, 60, 59, 58],
}


def rotate(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    """Rodrigues: v rotated about ``axis`` by ``deg`` degrees."""
    k, t = axis / np.linalg.norm(axis), np.radians(deg)
    return v * np.cos(t) + np.cross(k, v) * np.sin(t) + k * np.dot(k, v) * (1 - np.cos(t))


def chain(
    start: np.ndarray, d: np.ndarray, axis: np.ndarray, turns: list[float]
) -> list[np.ndarray]:
    """Points of a planar chain: each segment turns by the next angle about ``axis`` (⊥ d)."""
    points, seg = [start], d / np.linalg.norm(d)
    for turn in [0.0, *turns]:
        seg = rotate(seg, axis, turn)
        points.append(points[-1] + 0.04 * seg)
    return points


def build_skeleton(a: dict[str, float], side: str) -> tuple[np.ndarray, np.ndarray]:
    """Body (8, 3) and hand (21, 3), camera axes (y down), whose 18 angles are exactly ``a``."""
    out = 1.0 if side == "right" else -1.0
    lateral, forward = np.array([out, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])
    mid_sh = 0.5 * rotate(np.array([0.0, -1.0, 0.0]), lateral, out * a["trunk"])
    body = {f"{s}_hip": 0.15 * (1 if s == side else -1) * lateral for s in ("left", "right")}
    body |= {f"{s}_shoulder": mid_sh + 0.19 * (1 if s == side else -1) * lateral
             for s in ("left", "right")}  # fmt: skip
    sh, hip = body[f"{side}_shoulder"], body[f"{side}_hip"]
    down = (hip - sh) / np.linalg.norm(hip - sh)
    swing = np.cross(down, forward)  # upper arm swings forward from the trunk line
    upper = rotate(down, swing, a["shoulder"])
    body[f"{side}_elbow"] = sh + 0.3 * upper
    fore = rotate(upper, swing, a["elbow"])
    body[f"{side}_wrist"] = wrist = body[f"{side}_elbow"] + 0.26 * fore
    other = "left" if side == "right" else "right"
    body[f"{other}_elbow"] = body[f"{other}_shoulder"] + (0, 0.3, 0)
    body[f"{other}_wrist"] = body[f"{other}_elbow"] + (0, 0, -0.25)
    palm = rotate(fore, swing, a["wrist"])
    normal = np.cross(palm, swing)
    hand = np.zeros((21, 3))
    hand[0] = wrist
    for k, finger in enumerate(("index", "middle", "ring", "little")):
        d = rotate(palm, normal, 8.0 * (k - 1))  # splayed; the middle finger is the palm line
        turns = [a[f"{finger}_{j}"] for j in ("mcp", "pip", "dip")]
        hand[5 + 4 * k : 9 + 4 * k] = chain(wrist, d, np.cross(d, normal), turns)[1:]
    d = rotate(palm, normal, 40.0)
    cmc = wrist + 0.03 * palm + 0.02 * np.cross(normal, palm)
    hand[1:5] = chain(cmc, d, np.cross(d, normal), [a["thumb_mcp"], a["thumb_ip"]])
    return np.array([body[n] for n in BODY_JOINTS]), hand


ANGLES = {
    **{n: 10.0 + 3.0 * i for i, n in enumerate(ANGLE_NAMES)},
    "shoulder": 40.0,
    "elbow": 90.0,
    "wrist": 20.0,
    "trunk": 10.0,
}


def person(
    side: str = "right",
    angles: dict[str, float] | None = None,
    cam_t: tuple[float, float, float] = (0.0, 0.2, 2.5),
    offset: tuple[float, float, float] = (0.03, 0.1, 0.02),
) -> dict[str, Any]:
    """One upstream output dict: a known skeleton scattered into MHR-70 order, plus junk."""
    body, hand = build_skeleton(angles or ANGLES, side)
    rng = np.random.default_rng(0)
    kp3d = rng.normal(0.0, 0.3, (70, 3))  # every other MHR keypoint is noise
    for name, idx in MHR_OF_BODY.items():
        kp3d[idx] = body[BODY_JOINTS.index(name)]
    kp3d[MHR_OF_HAND[side]] = hand
    kp3d += offset  # MHR's own origin is not the mid-hip
    cam = kp3d + np.asarray(cam_t)
    kp2d = FOCAL * cam[:, :2] / cam[:, 2:] + (W / 2, H / 2)
    return {
        "pred_keypoints_3d": kp3d.astype(np.float32),
        "pred_keypoints_2d": kp2d.astype(np.float32),
        "pred_cam_t": np.asarray(cam_t, dtype=np.float32),
        "focal_length": np.float32(FOCAL),
        "bbox": np.array([0, 0, W, H], dtype=np.float32),
    }


class FakeEstimator:
    """Stands in for upstream SAM3DBodyEstimator: returns queued outputs, records calls."""

    def __init__(self, outputs: list[list[dict[str, Any]]]) -> None:
        self.outputs = list(outputs)
        self.calls: list[dict[str, Any]] = []

    def process_one_image(self, img: np.ndarray, **kwargs: Any) -> list[dict[str, Any]]:
        self.calls.append({"shape": img.shape, **kwargs})
        return self.outputs.pop(0)


def frame() -> np.ndarray:
    return np.zeros((H, W, 3), np.uint8)


@pytest.mark.parametrize("side", ["right", "left"])
def test_known_angles_survive_the_mapping(side: str) -> None:
    est = SAM3DBodyPoseEstimator(estimator=FakeEstimator([[person(side)]] * 3))
    frames = [(t / 30.0, est.estimate(frame(), side)) for t in range(3)]  # type: ignore[arg-type]
    assert all(f.note == "" for _, f in frames)
    seq = PoseSequence.stack(frames, hand=side, backend=est.name, image_size=(W, H))  # type: ignore[arg-type]
    angles = compute_angles(seq, pitch_deg=0.0)
    assert angles.valid.all()
    expected = np.array([ANGLES[n] for n in ANGLE_NAMES])
    np.testing.assert_allclose(angles.values, np.broadcast_to(expected, (3, 18)), atol=1e-3)


def test_frame_shapes_origin_and_images() -> None:
    p = person("right")
    f = mhr70_to_frame(p["pred_keypoints_3d"], p["pred_keypoints_2d"], "right", (W, H))
    assert f.body_world.shape == (8, 3) and f.hand_world.shape == (21, 3)
    assert f.body_image.shape == (8, 2) and f.hand_image.shape == (21, 2)
    # Hip-centred like MediaPipe; the hand's wrist is the body's wrist (one frame of reference).
    np.testing.assert_allclose(f.body_world[[6, 7]].mean(axis=0), 0.0, atol=1e-6)
    np.testing.assert_allclose(f.hand_world[0], f.body_world[BODY_JOINTS.index("right_wrist")])
    np.testing.assert_allclose(f.body_image[0], p["pred_keypoints_2d"][5])
    np.testing.assert_allclose(f.hand_image[4], p["pred_keypoints_2d"][21])  # right thumb tip
    assert f.hand_score == 1.0 and np.all(f.body_visibility == 1.0)


def test_left_hand_is_the_anatomical_left() -> None:
    p = person("right")
    f = mhr70_to_frame(p["pred_keypoints_3d"], p["pred_keypoints_2d"], "left", (W, H))
    np.testing.assert_allclose(f.hand_image[0], p["pred_keypoints_2d"][62])
    np.testing.assert_allclose(f.hand_image[8], p["pred_keypoints_2d"][46])  # left index tip


def test_keypoints_outside_the_image_are_not_visible() -> None:
    p = person("right", cam_t=(3.0, 0.2, 2.5))  # body pushed far right, out of frame
    f = mhr70_to_frame(p["pred_keypoints_3d"], p["pred_keypoints_2d"], "right", (W, H))
    assert np.all(f.body_visibility == 0.0)
    assert f.hand_score == 0.0 and "outside" in f.note


def test_bad_keypoint_shape_raises() -> None:
    with pytest.raises(ValueError, match="keypoints_3d"):
        mhr70_to_frame(np.zeros((17, 3)), np.zeros((70, 2)), "right", (W, H))


def test_patient_chosen_among_several_people() -> None:
    therapist = person("right", cam_t=(-0.8, 0.2, 2.5))  # in view, left fifth of the image
    patient = person("right", angles={**ANGLES, "elbow": 45.0})
    fake = FakeEstimator([[therapist, patient], [patient, therapist], [therapist], []])
    est = SAM3DBodyPoseEstimator(estimator=fake, bbox_threshold=0.7)
    first, second, third, fourth = (est.estimate(frame(), "right") for _ in range(4))
    np.testing.assert_allclose(first.body_image, second.body_image)
    np.testing.assert_allclose(
        first.body_image[0], patient["pred_keypoints_2d"][5].astype(float), rtol=1e-6
    )
    assert third.note == "another person in view (not the patient)"
    assert np.isnan(third.body_world).all()
    assert fourth.note == "no person detected"
    assert fake.calls[0]["bbox_thr"] == 0.7 and fake.calls[0]["shape"] == (H, W, 3)


def test_reset_forgets_the_patient() -> None:
    right = person("right", cam_t=(0.8, 0.2, 2.5))  # a jump of several shoulder widths
    est = SAM3DBodyPoseEstimator(estimator=FakeEstimator([[person()], [right], [person()]]))
    assert est.estimate(frame(), "right").note == ""
    assert est.estimate(frame(), "right").note.startswith("another person")
    est.reset()
    assert est.estimate(frame(), "right").note == ""


def test_rejects_non_rgb_input() -> None:
    est = SAM3DBodyPoseEstimator(estimator=FakeEstimator([]))
    with pytest.raises(ValueError, match="uint8 RGB"):
        est.estimate(np.zeros((H, W), np.uint8), "right")


def test_registered_by_name() -> None:
    assert "sam3d_body" in available_backends()
    est = create_estimator("sam3d_body", estimator=FakeEstimator([]))
    assert est.name == "sam3d_body"


# ---- loading and its clear errors -----------------------------------------------------------


@pytest.fixture
def weights(tmp_path: Path) -> tuple[Path, Path]:
    ckpt = tmp_path / "sam-3d-body-dinov3" / "model.ckpt"
    mhr = ckpt.parent / "assets" / "mhr_model.pt"
    mhr.parent.mkdir(parents=True)
    ckpt.write_bytes(b"fake")
    mhr.write_bytes(b"fake")
    return ckpt, mhr


@pytest.fixture
def fake_upstream(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """A stand-in ``sam_3d_body`` package and a CUDA-less ``torch``; records the calls."""
    calls: dict[str, Any] = {}
    mod = types.ModuleType("sam_3d_body")
    mod.__version__ = "1.0.0"  # type: ignore[attr-defined]

    def load_sam_3d_body(checkpoint_path: str, device: str = "cuda", mhr_path: str = "") -> Any:
        calls["load"] = dict(checkpoint_path=checkpoint_path, device=device, mhr_path=mhr_path)
        return "MODEL", "CFG"

    class SAM3DBodyEstimator:
        def __init__(self, **kwargs: Any) -> None:
            calls["estimator"] = kwargs

    mod.load_sam_3d_body = load_sam_3d_body  # type: ignore[attr-defined]
    mod.SAM3DBodyEstimator = SAM3DBodyEstimator  # type: ignore[attr-defined]
    torch = types.ModuleType("torch")
    torch.cuda = types.SimpleNamespace(is_available=lambda: False)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "sam_3d_body", mod)
    monkeypatch.setitem(sys.modules, "torch", torch)
    return calls


def test_missing_package_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, weights: tuple[Path, Path]
) -> None:
    monkeypatch.setitem(sys.modules, "sam_3d_body", None)  # import fails
    with pytest.raises(BackendUnavailableError, match="sam_3d_body") as info:
        SAM3DBodyPoseEstimator(*weights, detector=None)
    assert "pip install" in info.value.reason and info.value.code == "backend_unavailable"


@pytest.mark.parametrize("missing", ["checkpoint", "MHR model"])
def test_missing_weights_are_a_clear_error(
    fake_upstream: dict[str, Any], weights: tuple[Path, Path], missing: str
) -> None:
    ckpt, mhr = weights
    (ckpt if missing == "checkpoint" else mhr).unlink()
    with pytest.raises(BackendUnavailableError, match=f"{missing} file not found"):
        SAM3DBodyPoseEstimator(ckpt, mhr, device="cpu", detector=None)
    assert "load" not in fake_upstream


def test_missing_detector_weights_are_a_clear_error(
    fake_upstream: dict[str, Any], weights: tuple[Path, Path]
) -> None:
    with pytest.raises(BackendUnavailableError, match="detector_path"):
        SAM3DBodyPoseEstimator(*weights, device="cpu", detector="vitdet")


def test_no_cuda_is_a_clear_error(
    fake_upstream: dict[str, Any], weights: tuple[Path, Path]
) -> None:
    with pytest.raises(BackendUnavailableError, match="CUDA") as info:
        SAM3DBodyPoseEstimator(*weights, detector=None)
    assert "device='cpu'" in info.value.reason
    assert "load" not in fake_upstream


def test_cpu_when_asked_loads_with_upstream_signature(
    fake_upstream: dict[str, Any], weights: tuple[Path, Path]
) -> None:
    ckpt, mhr = weights
    est = SAM3DBodyPoseEstimator(ckpt, mhr, device="cpu", detector=None)
    assert fake_upstream["load"] == dict(checkpoint_path=str(ckpt), device="cpu", mhr_path=str(mhr))
    assert fake_upstream["estimator"] == dict(
        sam_3d_body_model="MODEL", model_cfg="CFG", human_detector=None
    )
    assert est.version == "sam_3d_body 1.0.0 (sam-3d-body-dinov3)"
