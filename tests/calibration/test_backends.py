"""Optional SegMAN / SAM 3D Objects adapters: clear errors when absent, glue tested with fakes."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.backends.sam3d_objects import (
    Sam3dObjectsPointMap,
    pytorch3d_to_opencv,
)
from worker.pipeline.calibration.backends.segman import SegmanSegmenter
from worker.pipeline.calibration.masks import available_segmenters
from worker.pipeline.calibration.pointmap import available_point_map_sources
from worker.pipeline.errors import BackendUnavailableError, CalibrationError


def test_registry_names() -> None:
    assert {"wood_color", "segman"} <= set(available_segmenters())
    assert {"box_geometry", "sam3d_objects"} <= set(available_point_map_sources())


def test_segman_without_weights_or_package(tmp_path: Path) -> None:
    with pytest.raises(BackendUnavailableError, match=r"checkpoint|config"):
        SegmanSegmenter(config_path=None, checkpoint_path=None)
    cfg, ckpt = tmp_path / "segman.py", tmp_path / "segman.pth"
    cfg.write_text("")
    ckpt.write_bytes(b"")
    with pytest.raises(BackendUnavailableError, match="mmsegmentation"):
        SegmanSegmenter(config_path=cfg, checkpoint_path=ckpt)  # mmseg is not installed here


def test_segman_glue_with_a_fake_api(tmp_path: Path) -> None:
    cfg, ckpt = tmp_path / "segman.py", tmp_path / "segman.pth"
    cfg.write_text("")
    ckpt.write_bytes(b"")
    calls: dict[str, object] = {}

    def init_segmentor(config: str, checkpoint: str, device: str) -> str:
        calls["init"] = (config, checkpoint, device)
        return "model"

    def inference_segmentor(model: str, img: np.ndarray) -> list[np.ndarray]:
        calls["bgr_first_pixel"] = tuple(img[0, 0])
        out = np.zeros(img.shape[:2], np.int64)
        out[2:4] = 1
        out[4:6] = 2
        return [out]

    api = SimpleNamespace(init_segmentor=init_segmentor, inference_segmentor=inference_segmentor)
    seg = SegmanSegmenter(cfg, ckpt, device="cpu", api=api)
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[0, 0] = (10, 20, 30)
    mask = seg.segment(rgb)
    assert calls["init"] == (str(cfg), str(ckpt), "cpu")
    assert calls["bgr_first_pixel"] == (30, 20, 10)  # mmseg is fed BGR
    assert mask.dtype == np.uint8 and set(np.unique(mask)) == {0, 1, 2}

    bad = SimpleNamespace(init_segmentor=init_segmentor,
                          inference_segmentor=lambda m, i: [np.full(i.shape[:2], 7)])  # fmt: skip
    with pytest.raises(BackendUnavailableError, match="class ids"):
        SegmanSegmenter(cfg, ckpt, api=bad).segment(rgb)


def test_sam3d_without_config() -> None:
    with pytest.raises(BackendUnavailableError, match="pipeline config"):
        Sam3dObjectsPointMap(config_path=None)


def test_pytorch3d_axes_to_opencv() -> None:
    # PyTorch3D: x left, y up. A point up and to the left is at negative x, y in OpenCV.
    assert np.allclose(pytorch3d_to_opencv(np.array([1.0, 2.0, 3.0])), [-1.0, -2.0, 3.0])


def test_sam3d_glue_with_a_fake_model() -> None:
    """A fake SAM 3D Objects returning a front-face plane in PyTorch3D axes at pitch 25°."""
    h, w, f, pitch = 40, 60, 60.0, 25.0
    p = np.radians(pitch)
    normal = np.array([0.0, -np.sin(p), np.cos(p)])  # OpenCV inward normal of the front face
    u, v = np.meshgrid(np.arange(w) - w / 2, np.arange(h) - h / 2)
    rays = np.stack([u / f, v / f, np.ones_like(u, float)], axis=-1)
    opencv = rays / (rays @ normal)[..., None]
    torch3d = opencv * [-1.0, -1.0, 1.0]
    seen: dict[str, object] = {}

    def fake(image: np.ndarray, mask: np.ndarray, seed: int) -> dict[str, np.ndarray]:
        seen["mask_pixels"] = int(mask.sum())
        seen["seed"] = seed
        return {"pointmap": np.moveaxis(torch3d, -1, 0)[None]}  # (1, 3, H, W) like a tensor

    mask = np.zeros((h, w), np.uint8)
    mask[10:30, 5:55] = 1
    mask[5:10, 5:55] = 2
    frames = [(0, np.zeros((h, w, 3), np.uint8))]

    class FakeSegmenter:
        name = "fake"

        def segment(self, rgb: np.ndarray) -> np.ndarray:
            return mask

    from worker.pipeline.calibration import CalibrationParams
    from worker.pipeline.calibration.masks import register_segmenter
    from worker.pipeline.calibration.pointmap import register_point_map_source

    register_segmenter("fake_for_test", FakeSegmenter)
    register_point_map_source("sam3d_fake_for_test", lambda: Sam3dObjectsPointMap(inference=fake))
    params = CalibrationParams(segmenter="fake_for_test", point_map="sam3d_fake_for_test")
    cal = calibrate_frames(frames, "auto", params)
    assert cal.pitch_deg == pytest.approx(pitch, abs=1e-6)
    assert seen == {"mask_pixels": int((mask > 0).sum()), "seed": 42}

    missing = Sam3dObjectsPointMap(inference=lambda *a, **k: {"gs": None})
    with pytest.raises(BackendUnavailableError, match="pointmap"):
        missing.point_map(frames[0][1], mask)


def test_unknown_method() -> None:
    with pytest.raises(CalibrationError, match="Unknown calibration method"):
        calibrate_frames([(0, np.zeros((4, 4, 3), np.uint8))], "magic")
