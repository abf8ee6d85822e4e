"""``bbt doctor --backend NAME``: loads each GPU backend from the settings and runs one frame.

Here the upstream code is the fakes in ``tests/fake_upstream`` (and, for the two out-of-process
models, this venv's Python as "their" interpreter); without them the command fails with the
adapter's clear message and status 2.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli import main
from app.config import get_settings
from worker.pipeline.calibration.backends import runner

FAKES = Path(__file__).resolve().parents[1] / "fake_upstream"
UPSTREAM_MODULES = ("sam_3d_body", "tools", "tools.build_detector")


@pytest.fixture(autouse=True)
def _clean(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    for name in (
        "FAKE_MMCV_VERSION",
        "FAKE_SEGMAN_CLASSES",
        "FAKE_POINTMAP",
        "CUDA_VISIBLE_DEVICES",
    ):
        monkeypatch.delenv(name, raising=False)
    get_settings.cache_clear()
    yield
    runner.close_all()
    get_settings.cache_clear()
    for name in UPSTREAM_MODULES:
        sys.modules.pop(name, None)


def doctor(capsys: pytest.CaptureFixture[str], backend: str) -> tuple[int, dict[str, str], str]:
    code = main(["doctor", "--backend", backend])
    out, err = capsys.readouterr()
    lines = dict(line.split(None, 1) for line in out.splitlines() if " " in line)
    return code, lines, err


def test_segman(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, ckpt = tmp_path / "segman_bbt.py", tmp_path / "segman_bbt.pth"
    cfg.write_text("")
    ckpt.write_bytes(b"")
    monkeypatch.setenv("BBT_SEGMAN_PYTHON", sys.executable)
    monkeypatch.setenv("BBT_SEGMAN_REPO", str(FAKES / "SegMAN"))
    monkeypatch.setenv("BBT_SEGMAN_CONFIG", str(cfg))
    monkeypatch.setenv("BBT_SEGMAN_CHECKPOINT", str(ckpt))
    code, lines, err = doctor(capsys, "segman")
    assert code == 0, err
    assert "mmseg 0.30.0, mmcv 1.7.2" in lines["python"]
    assert "not a git checkout" in lines["upstream"]
    assert lines["frame"].startswith("1280x720 (synthetic grey frame)")
    assert "background 100.0%" in lines["frame"] and lines["result"] == "ok"


def test_segman_not_set_up(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = doctor(capsys, "segman")
    assert code == 2 and err.startswith("error: The SegMAN config file was not found")


def test_sam3d_objects(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "pipeline.yaml"
    cfg.write_text("")
    monkeypatch.setenv("BBT_SAM3D_OBJECTS_PYTHON", sys.executable)
    monkeypatch.setenv("BBT_SAM3D_OBJECTS_REPO", str(FAKES / "sam-3d-objects"))
    monkeypatch.setenv("BBT_SAM3D_OBJECTS_CONFIG", str(cfg))
    code, lines, err = doctor(capsys, "sam3d_objects")
    assert code == 0, err
    assert "point map 1280x720 (returned 3x720x1280), 100.0% finite" in lines["frame"]


def test_sam3d_body(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch

    root = tmp_path / "sam-3d-body"
    shutil.copytree(FAKES / "sam-3d-body", root)
    for name in UPSTREAM_MODULES:
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.syspath_prepend(str(root))  # as PYTHONPATH=/opt/sam-3d-body does
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: False)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i=0: "NVIDIA H100")
    ckpt = tmp_path / "dinov3" / "model.ckpt"
    mhr = ckpt.parent / "assets" / "mhr_model.pt"
    mhr.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")
    mhr.write_bytes(b"")
    (tmp_path / "vitdet").mkdir()
    (tmp_path / "vitdet" / "model_final_f05665.pkl").write_bytes(b"")
    monkeypatch.setenv("BBT_SAM3D_BODY_CHECKPOINT", str(ckpt))
    monkeypatch.setenv("BBT_SAM3D_BODY_MHR_PATH", str(mhr))
    monkeypatch.setenv("BBT_SAM3D_BODY_DETECTOR_PATH", str(tmp_path / "vitdet"))
    code, lines, err = doctor(capsys, "sam3d_body")
    assert code == 0, err
    assert "GPU NVIDIA H100 (cuda -> cuda)" in lines["python"]
    assert lines["frame"].endswith("no person detected")
    assert lines["focal"] == "cam_int 1004.6 px (prior 65° hfov)"


def test_sam3d_body_not_installed(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "sam_3d_body", None)
    code, _, err = doctor(capsys, "sam3d_body")
    assert code == 2 and "PYTHONPATH" in err
