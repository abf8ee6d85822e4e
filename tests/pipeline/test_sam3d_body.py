"""SAM 3D Body backend glue: MHR-70 mapping, patient choice, and clear errors (no GPU needed).

The upstream model is replaced by a fake estimator whose ``process_one_image`` returns known
MHR-70 keypoints built from a synthetic skeleton with chosen joint angles.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from worker.pipeline.camera import DEFAULT_HFOV_DEG, focal_from_hfov, intrinsics
from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.kinematics import ANGLE_NAMES, compute_angles
from worker.pipeline.pose.base import (
    BODY_JOINTS,
    PoseSequence,
    available_backends,
    create_estimator,
)
from worker.pipeline.pose.sam3d_body import SAM3DBodyPoseEstimator, mhr70_to_frame
from worker.pipeline.pose.sam3d_body_setup import UPSTREAM_COMMIT, find_upstream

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
    """Stands in for upstream SAM3DBodyEstimator: returns queued outputs, records calls.

    Like upstream it calls ``cam_int.to(...)`` (so a numpy array fails) and, without
    ``cam_int``, uses the image diagonal as the focal length.
    """

    def __init__(self, outputs: list[list[dict[str, Any]]]) -> None:
        self.outputs = list(outputs)
        self.calls: list[dict[str, Any]] = []

    def process_one_image(
        self, img: np.ndarray, cam_int: Any = None, **kwargs: Any
    ) -> list[dict[str, Any]]:
        h, w = img.shape[:2]
        k = cam_int.to("cpu") if cam_int is not None else None
        focal = float(k[0, 0, 0]) if k is not None else float(np.hypot(w, h))
        self.calls.append({"shape": img.shape, "cam_int": k, "focal": focal, **kwargs})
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


# ---- the focal length handed to upstream -----------------------------------------------------


def test_cam_int_is_the_pipelines_focal_as_a_torch_tensor() -> None:
    import torch

    fake = FakeEstimator([[person()], [person()], [person()]])
    est = SAM3DBodyPoseEstimator(estimator=fake)
    est.estimate(frame(), "right")
    k = fake.calls[0]["cam_int"]
    assert isinstance(k, torch.Tensor) and k.shape == (1, 3, 3) and k.dtype == torch.float32
    prior = focal_from_hfov(W, DEFAULT_HFOV_DEG)  # not upstream's diagonal default
    assert fake.calls[0]["focal"] == pytest.approx(prior, rel=1e-6)
    np.testing.assert_allclose(k[0].numpy(), intrinsics(prior, (W, H)), rtol=1e-6)
    assert est.camera == {"focal_px": pytest.approx(prior), "image_size": [W, H],
                          "source": "prior 65° hfov"}  # fmt: skip
    assert est.version.endswith(f"f={prior:.0f}px(prior 65° hfov)")
    # A calibrated focal length, given at the recording's size; the worker's frames are smaller.
    est.set_focal(1500.0, (1920, 1080), "calibration")
    est.estimate(frame(), "right")
    assert fake.calls[1]["focal"] == pytest.approx(1500.0 * W / 1920)
    assert est.camera["source"] == "calibration" and "(calibration)" in est.version
    assert len(est.version) <= 64  # analyses.backend_version is String(64)
    with pytest.raises(ValueError, match="positive"):
        est.set_focal(float("nan"), None)


def test_known_focal_option() -> None:
    fake = FakeEstimator([[person()]])
    SAM3DBodyPoseEstimator(estimator=fake, focal_px=900.0).estimate(frame(), "right")
    assert fake.calls[0]["focal"] == pytest.approx(900.0)


# ---- loading through the fake upstream checkout (tests/fake_upstream/sam-3d-body) -----------

FAKE_CHECKOUT = Path(__file__).resolve().parents[1] / "fake_upstream" / "sam-3d-body"
UPSTREAM_MODULES = ("sam_3d_body", "tools", "tools.build_detector")


@pytest.fixture
def checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the fake checkout, at the pinned commit, on the path like PYTHONPATH does."""
    root = tmp_path / "sam-3d-body"
    shutil.copytree(FAKE_CHECKOUT, root)
    (root / ".git").mkdir()
    (root / ".git" / "HEAD").write_text(UPSTREAM_COMMIT + "\n")
    for name in UPSTREAM_MODULES:
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.syspath_prepend(str(root))
    return root


@pytest.fixture(autouse=True)
def _forget_upstream_modules() -> Any:
    yield
    for name in UPSTREAM_MODULES:
        sys.modules.pop(name, None)


@pytest.fixture
def weights(tmp_path: Path) -> tuple[Path, Path, Path]:
    ckpt = tmp_path / "sam-3d-body-dinov3" / "model.ckpt"
    mhr = ckpt.parent / "assets" / "mhr_model.pt"
    vitdet = tmp_path / "vitdet"
    mhr.parent.mkdir(parents=True)
    vitdet.mkdir()
    ckpt.write_bytes(b"fake")
    mhr.write_bytes(b"fake")
    (vitdet / "model_final_f05665.pkl").write_bytes(b"fake")
    return ckpt, mhr, vitdet


@pytest.fixture
def gpu(monkeypatch: pytest.MonkeyPatch) -> dict[str, bool]:
    """Pretend torch sees a CUDA GPU that nothing has used yet in this process."""
    import torch

    state = {"initialized": False}
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: state["initialized"])
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES")  # restored to unset afterwards
    return state


def calls() -> dict[str, Any]:
    return sys.modules["sam_3d_body"].CALLS  # type: ignore[no-any-return]


def load(weights: tuple[Path, Path, Path], **kwargs: Any) -> SAM3DBodyPoseEstimator:
    ckpt, mhr, vitdet = weights
    return SAM3DBodyPoseEstimator(ckpt, mhr, detector_path=vitdet, **kwargs)


def test_missing_package_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, weights: tuple[Path, Path, Path]
) -> None:
    monkeypatch.setitem(sys.modules, "sam_3d_body", None)  # import fails
    with pytest.raises(BackendUnavailableError, match="sam_3d_body") as info:
        load(weights, detector=None)
    assert "PYTHONPATH" in info.value.reason and "no setup.py" in info.value.reason
    assert info.value.code == "backend_unavailable"


def test_found_through_pythonpath_in_a_fresh_interpreter(checkout: Path) -> None:
    """The documented route: PYTHONPATH=<checkout> makes sam_3d_body *and* tools importable."""
    repo = Path(__file__).resolve().parents[2]
    code = "from worker.pipeline.pose.sam3d_body_setup import find_upstream; print(find_upstream())"
    env = {**os.environ, "PYTHONPATH": f"{checkout}{os.pathsep}{repo}"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)  # fmt: skip
    assert Path(out.stdout.strip()) == checkout.resolve()
    env["PYTHONPATH"] = str(repo)  # without the checkout
    failed = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=120)  # fmt: skip
    assert failed.returncode != 0 and "PYTHONPATH" in failed.stderr


def test_another_tools_package_is_refused(
    checkout: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    other = tmp_path / "elsewhere" / "tools"
    other.mkdir(parents=True)
    (other / "__init__.py").write_text("")
    (other / "build_detector.py").write_text("")
    monkeypatch.syspath_prepend(str(other.parent))  # first on the path: shadows upstream's
    with pytest.raises(BackendUnavailableError, match="shadows upstream"):
        find_upstream()


@pytest.mark.parametrize("missing", ["checkpoint", "MHR model"])
def test_missing_weights_are_a_clear_error(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path], missing: str
) -> None:
    ckpt, mhr, _ = weights
    (ckpt if missing == "checkpoint" else mhr).unlink()
    with pytest.raises(BackendUnavailableError, match=f"{missing} file not found"):
        load(weights)
    assert "load" not in calls()


def test_missing_detector_file_is_our_error_not_detectrons(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    _, _, vitdet = weights
    (vitdet / "model_final_f05665.pkl").unlink()
    from tools.build_detector import HumanDetector  # the fake, like upstream, asserts

    with pytest.raises(AssertionError, match="not found"):
        HumanDetector(name="vitdet", device="cuda", path=str(vitdet))
    with pytest.raises(BackendUnavailableError, match=r"model_final_f05665\.pkl not found"):
        load(weights)
    with pytest.raises(BackendUnavailableError, match="detector_path not set"):
        load((*weights[:2], None))  # type: ignore[arg-type]
    assert "load" not in calls()


def test_detector_file_itself_is_accepted(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    ckpt, mhr, vitdet = weights
    SAM3DBodyPoseEstimator(ckpt, mhr, detector_path=vitdet / "model_final_f05665.pkl")
    assert calls()["detector"] == dict(name="vitdet", device="cuda", path=str(vitdet))


def test_no_cuda_is_a_clear_error(
    checkout: Path, weights: tuple[Path, Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(BackendUnavailableError, match="needs a CUDA GPU"):
        load(weights)
    assert "load" not in calls()


@pytest.mark.parametrize("device", ["cpu", "mps", "cuda:x"])
def test_device_must_be_cuda(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path], device: str
) -> None:
    with pytest.raises(BackendUnavailableError, match="CUDA GPU only"):
        load(weights, device=device)


def test_fake_upstream_fails_on_another_gpu_like_upstream(checkout: Path) -> None:
    import sam_3d_body  # the fake

    model, cfg = sam_3d_body.load_sam_3d_body("x", device="cuda:1")
    est = sam_3d_body.SAM3DBodyEstimator(sam_3d_body_model=model, model_cfg=cfg)
    with pytest.raises(RuntimeError, match="same device"):
        est.process_one_image(frame())


def test_cuda_index_becomes_cuda_visible_devices(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    est = load(weights, device="cuda:1")
    assert os.environ["CUDA_VISIBLE_DEVICES"] == "1"
    assert calls()["load"]["device"] == "cuda"  # what upstream's "cuda" batches match
    assert calls()["load"]["cuda_visible_devices"] == "1"
    assert calls()["detector"]["device"] == "cuda"
    calls()["estimator"]  # built
    assert est.estimate(frame(), "right").note == "no person detected"  # runs, no mismatch
    assert est.upstream["device"] == "cuda:1 -> cuda"


def test_cuda_index_after_cuda_started_is_refused(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    gpu["initialized"] = True
    with pytest.raises(BackendUnavailableError, match="CUDA_VISIBLE_DEVICES=1"):
        load(weights, device="cuda:1")
    assert "CUDA_VISIBLE_DEVICES" not in os.environ
    assert load(weights, device="cuda:0").estimate(frame(), "right").note == "no person detected"


def test_loads_with_upstream_signature(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    ckpt, mhr, vitdet = weights
    est = load(weights)
    assert calls()["load"] == dict(checkpoint_path=str(ckpt), device="cuda", mhr_path=str(mhr),
                                   cuda_visible_devices=None)  # fmt: skip
    assert calls()["detector"] == dict(name="vitdet", device="cuda", path=str(vitdet))
    built = calls()["estimator"]
    assert built["model_cfg"] == "CFG" and built["human_detector"] is not None
    assert est.version == f"sam_3d_body {UPSTREAM_COMMIT[:7]} sam-3d-body-dinov3"
    assert "the pinned commit" in est.upstream["checkout"]
    # One frame through the fake upstream: our focal reaches it as cam_int.
    upstream = sys.modules["sam_3d_body"]
    est._estimator.outputs.append([person()])  # type: ignore[union-attr]
    assert est.estimate(frame(), "right").note == ""
    assert upstream.CALLS["frames"][-1]["focal"] == pytest.approx(focal_from_hfov(W))


def test_without_detector(
    checkout: Path, gpu: dict[str, bool], weights: tuple[Path, Path, Path]
) -> None:
    load((*weights[:2], None), detector=None)  # type: ignore[arg-type]
    assert calls()["estimator"]["human_detector"] is None and "detector" not in calls()
