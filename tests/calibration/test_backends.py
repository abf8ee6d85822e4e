"""SegMAN / SAM 3D Objects adapters: clear errors when absent; the real out-of-process path
run against fake upstream checkouts (``tests/fake_upstream``) that behave like upstream.

Each adapter starts ``child.py`` with the interpreter it is given; here that is this venv's own
Python, importing the fakes instead of mmseg / sam3d_objects.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from worker.pipeline.calibration import CalibrationParams, calibrate_frames
from worker.pipeline.calibration.backends import runner
from worker.pipeline.calibration.backends.sam3d_objects import (
    Sam3dObjectsPointMap,
    full_resolution,
    pytorch3d_to_opencv,
)
from worker.pipeline.calibration.backends.segman import SegmanSegmenter
from worker.pipeline.calibration.masks import available_segmenters, register_segmenter
from worker.pipeline.calibration.pointmap import (
    available_point_map_sources,
    register_point_map_source,
)
from worker.pipeline.errors import BackendUnavailableError, CalibrationError

FAKES = Path(__file__).resolve().parents[1] / "fake_upstream"
SEGMAN_REPO = FAKES / "SegMAN"
SAM3DO_REPO = FAKES / "sam-3d-objects"
PYTHON = sys.executable  # stands in for the model environment's interpreter


@pytest.fixture(autouse=True)
def _fresh_children(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    for name in ("FAKE_MMCV_VERSION", "FAKE_SEGMAN_CLASSES", "FAKE_POINTMAP", "FAKE_PITCH_DEG",
                 "CUDA_VISIBLE_DEVICES"):  # fmt: skip
        monkeypatch.delenv(name, raising=False)
    runner.close_all()
    yield
    runner.close_all()


@pytest.fixture
def segman_files(tmp_path: Path) -> tuple[Path, Path]:
    cfg, ckpt = tmp_path / "segman_bbt.py", tmp_path / "segman_bbt.pth"
    cfg.write_text("")
    ckpt.write_bytes(b"")
    return cfg, ckpt


def segman(files: tuple[Path, Path], **kwargs: object) -> SegmanSegmenter:
    options: dict[str, object] = {"python": PYTHON, "repo_path": SEGMAN_REPO} | kwargs
    return SegmanSegmenter(*files, **options)  # type: ignore[arg-type]


def test_registry_names() -> None:
    assert {"wood_color", "segman"} <= set(available_segmenters())
    assert {"box_geometry", "sam3d_objects"} <= set(available_point_map_sources())


# ---- SegMAN ----------------------------------------------------------------------------------


def test_segman_without_weights_or_environment(
    tmp_path: Path, segman_files: tuple[Path, Path]
) -> None:
    with pytest.raises(BackendUnavailableError, match=r"checkpoint|config"):
        SegmanSegmenter(config_path=None, checkpoint_path=None)
    with pytest.raises(BackendUnavailableError, match="BBT_SEGMAN_PYTHON") as info:
        SegmanSegmenter(*segman_files)
    assert "Python 3.10" in info.value.reason
    with pytest.raises(BackendUnavailableError, match="interpreter was not found"):
        SegmanSegmenter(*segman_files, python=tmp_path / "envs" / "segman" / "bin" / "python")
    with pytest.raises(BackendUnavailableError, match="CUDA GPU only"):
        segman(segman_files, device="cpu")


def test_segman_import_error_is_clear(segman_files: tuple[Path, Path], tmp_path: Path) -> None:
    # An environment without SegMAN's mmseg (here: a checkout with no segmentation/ package).
    with pytest.raises(BackendUnavailableError, match="mmseg could not be imported"):
        segman(segman_files, repo_path=tmp_path)


def test_segman_wrong_mmcv_is_caught_like_an_import_error(
    monkeypatch: pytest.MonkeyPatch, segman_files: tuple[Path, Path]
) -> None:
    monkeypatch.setenv("FAKE_MMCV_VERSION", "2.1.0")  # mmseg 0.30 asserts mmcv < 1.8.0
    with pytest.raises(BackendUnavailableError) as info:
        segman(segman_files)
    assert "refused the installed mmcv" in info.value.reason
    assert "MMCV==2.1.0 is used but incompatible" in info.value.reason
    assert "< 1.8.0" in info.value.reason


def test_segman_glue_out_of_process(segman_files: tuple[Path, Path]) -> None:
    seg = segman(segman_files)
    assert seg.info["mmseg"] == "0.30.0" and seg.info["mmcv"] == "1.7.2"
    assert seg.info["device"] == "cuda:0" and seg.info["cuda_visible_devices"] is None
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[2:4, :, 2] = 255  # blue in RGB: mmseg must get it as BGR channel 0
    rgb[4:6, :, 1] = 255  # green
    rgb[0:2, :, 0] = 255  # red: BGR channel 2, background for the fake
    mask = seg.segment(rgb)
    assert mask.dtype == np.uint8 and mask.shape == (6, 8)
    np.testing.assert_array_equal(mask[:, 0], [0, 0, 1, 1, 2, 2])
    # One process per configuration, reused by the next calibration.
    assert segman(segman_files)._process is seg._process


def test_segman_gets_the_configured_gpu_as_its_only_one(
    segman_files: tuple[Path, Path],
) -> None:
    seg = segman(segman_files, device="cuda:1")
    assert seg.info["device"] == "cuda:0" and seg.info["cuda_visible_devices"] == "1"


def test_segman_bad_output_and_crash(
    monkeypatch: pytest.MonkeyPatch, segman_files: tuple[Path, Path]
) -> None:
    rgb = np.zeros((4, 4, 3), np.uint8)
    monkeypatch.setenv("FAKE_SEGMAN_CLASSES", "7")
    with pytest.raises(BackendUnavailableError, match="class ids"):
        segman(segman_files).segment(rgb)
    runner.close_all()
    monkeypatch.delenv("FAKE_SEGMAN_CLASSES")
    seg = segman(segman_files)
    rgb[0, 0] = (3, 2, 1)  # the fake's trigger, (1, 2, 3) once flipped to BGR
    with pytest.raises(BackendUnavailableError, match="illegal memory access"):
        seg.segment(rgb)
    assert seg.segment(np.zeros((4, 4, 3), np.uint8)).shape == (4, 4)  # still serving
    with pytest.raises(ValueError, match="rgb must be"):
        seg.segment(np.zeros((4, 4), np.uint8))


# ---- SAM 3D Objects ------------------------------------------------------------------------


@pytest.fixture
def pipeline_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "checkpoints" / "hf" / "pipeline.yaml"
    path.parent.mkdir(parents=True)
    path.write_text("")
    return path


def sam3d(config: Path, **kwargs: object) -> Sam3dObjectsPointMap:
    options: dict[str, object] = {"repo_path": SAM3DO_REPO, "python": PYTHON} | kwargs
    return Sam3dObjectsPointMap(config, **options)  # type: ignore[arg-type]


def test_sam3d_without_config_checkout_or_environment(tmp_path: Path, pipeline_yaml: Path) -> None:
    with pytest.raises(BackendUnavailableError, match="pipeline config"):
        Sam3dObjectsPointMap(config_path=None)
    with pytest.raises(BackendUnavailableError, match="checkout was not found"):
        Sam3dObjectsPointMap(pipeline_yaml, repo_path=tmp_path)
    with pytest.raises(BackendUnavailableError, match="BBT_SAM3D_OBJECTS_PYTHON"):
        Sam3dObjectsPointMap(pipeline_yaml, repo_path=SAM3DO_REPO)


def test_sam3d_import_outside_conda(monkeypatch: pytest.MonkeyPatch, pipeline_yaml: Path) -> None:
    # notebook/inference.py reads os.environ["CONDA_PREFIX"] at import: a KeyError unguarded.
    monkeypatch.delenv("CONDA_PREFIX", raising=False)
    monkeypatch.setenv("CUDA_HOME", "/usr/local/cuda-12.1")
    source = sam3d(pipeline_yaml)
    assert source.info["cuda_home"] == "/usr/local/cuda-12.1"
    assert source.info["conda_prefix"].endswith("(set by bbt)")


def test_pytorch3d_axes_to_opencv() -> None:
    # PyTorch3D: x left, y up. A point up and to the left is at negative x, y in OpenCV.
    assert np.allclose(pytorch3d_to_opencv(np.array([1.0, 2.0, 3.0])), [-1.0, -2.0, 3.0])


def test_full_resolution_shapes() -> None:
    chw = np.random.default_rng(0).normal(size=(3, 4, 6))
    np.testing.assert_allclose(full_resolution(chw[None], (4, 6)), np.moveaxis(chw, 0, -1),
                               rtol=1e-6)  # fmt: skip
    assert full_resolution(np.zeros((270, 480, 3)), (1080, 1920)).shape == (1080, 1920, 3)
    with pytest.raises(BackendUnavailableError, match="aspect ratio"):
        full_resolution(np.zeros((3, 100, 100)), (1080, 1920))
    with pytest.raises(BackendUnavailableError, match="not a point map"):
        full_resolution(np.zeros((5, 5)), (5, 5))


HD = (1080, 1920)


def hd_calibration(source_factory: object) -> float:
    """Calibrate one HD frame with a fixed front-face mask and the given point-map source."""
    h, w = HD
    mask = np.zeros(HD, np.uint8)
    mask[300:800, 400:1500] = 1
    mask[200:300, 400:1500] = 2

    class FixedSegmenter:
        name = "fixed"

        def segment(self, rgb: np.ndarray) -> np.ndarray:
            return mask

    register_segmenter("fixed_for_test", FixedSegmenter)
    register_point_map_source("sam3d_for_test", source_factory)  # type: ignore[arg-type]
    params = CalibrationParams(segmenter="fixed_for_test", point_map="sam3d_for_test")
    cal = calibrate_frames([(0, np.zeros((h, w, 3), np.uint8))], "auto", params)
    assert cal.pitch_deg is not None
    return cal.pitch_deg


def test_sam3d_hd_frame_full_resolution(
    monkeypatch: pytest.MonkeyPatch, pipeline_yaml: Path
) -> None:
    """1920×1080: upstream's ``__call__`` would downsample to 480×270 (and, in the fake, fail
    like the ≥ 32 GB generation); the adapter's ``compute_pointmap`` call gets (3, 1080, 1920)."""
    monkeypatch.setenv("FAKE_PITCH_DEG", "25")
    source = sam3d(pipeline_yaml)
    pm = source.point_map(np.zeros((*HD, 3), np.uint8), np.ones(HD, np.uint8))
    assert pm.points.shape == (*HD, 3)
    assert pm.details["point_map_returned_shape"] == [3, *HD]
    assert hd_calibration(lambda: source) == pytest.approx(25.0, abs=1e-3)  # float32 map


def test_sam3d_downsampled_map_is_upsampled(
    monkeypatch: pytest.MonkeyPatch, pipeline_yaml: Path
) -> None:
    monkeypatch.setenv("FAKE_PITCH_DEG", "18")
    monkeypatch.setenv("FAKE_POINTMAP", "downsampled")  # upstream's _down_sample_img: ×0.25
    source = sam3d(pipeline_yaml)
    pm = source.point_map(np.zeros((*HD, 3), np.uint8), np.ones(HD, np.uint8))
    assert pm.details["point_map_returned_shape"] == [3, 270, 480]
    assert pm.points.shape == (*HD, 3)
    assert hd_calibration(lambda: source) == pytest.approx(18.0, abs=1e-3)


def test_sam3d_rejects_mismatched_mask(pipeline_yaml: Path) -> None:
    with pytest.raises(ValueError, match="expected"):
        sam3d(pipeline_yaml).point_map(np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4)))


def test_unknown_method() -> None:
    with pytest.raises(CalibrationError, match="Unknown calibration method"):
        calibrate_frames([(0, np.zeros((4, 4, 3), np.uint8))], "magic")
