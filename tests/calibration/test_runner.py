"""The out-of-process runner: message format, device rule, commit lookup, and how it fails."""

from __future__ import annotations

import io
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from worker.pipeline.calibration.backends import runner
from worker.pipeline.calibration.backends.child import (
    decode,
    encode,
    read_message,
    write_message,
)
from worker.pipeline.errors import BackendUnavailableError


@pytest.fixture(autouse=True)
def _no_leftover_children() -> Iterator[None]:
    yield
    runner.close_all()


def script(tmp_path: Path, body: str) -> Path:
    """An executable that stands in for a model environment's ``python``."""
    path = tmp_path / "python"
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


# ---- message format ------------------------------------------------------------------------


def test_messages_round_trip_arrays_and_meta() -> None:
    arrays = {"bgr": np.arange(24, dtype=np.uint8).reshape(2, 4, 3), "f": np.eye(3)}
    meta, back = decode(encode({"op": "segment", "n": 1}, arrays))
    assert meta == {"op": "segment", "n": 1}
    assert back.keys() == arrays.keys()
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], v)
        assert back[k].dtype == v.dtype


def test_stream_framing_and_end_of_input() -> None:
    buf = io.BytesIO()
    write_message(buf, {"op": "a"})
    write_message(buf, {"op": "b"}, {"x": np.ones(3)})
    buf.seek(0)
    first, second = read_message(buf), read_message(buf)
    assert first is not None and first[0] == {"op": "a"}
    assert second is not None and second[1]["x"].tolist() == [1.0, 1.0, 1.0]
    assert read_message(buf) is None


def test_object_arrays_are_never_unpickled() -> None:
    with pytest.raises(ValueError):
        decode(encode({}, {"evil": np.array([object()], dtype=object)}))


# ---- device rule ---------------------------------------------------------------------------


@pytest.mark.parametrize(("device", "index"), [("cuda", 0), ("cuda:0", 0), (" cuda:3 ", 3)])
def test_gpu_index(device: str, index: int) -> None:
    assert runner.gpu_index(device, "M") == index


@pytest.mark.parametrize("device", ["cpu", "mps", "cuda:x", "gpu", ""])
def test_gpu_index_refuses_the_rest(device: str) -> None:
    with pytest.raises(BackendUnavailableError, match="CUDA GPU only"):
        runner.gpu_index(device, "SegMAN")


def test_visible_devices() -> None:
    assert runner.visible_devices(0, None) is None
    assert runner.visible_devices(0, "3") is None
    assert runner.visible_devices(2, None) == "2"
    assert runner.visible_devices(1, "4, 6") == "6"
    with pytest.raises(BackendUnavailableError, match="shows only 2"):
        runner.visible_devices(2, "4,6")


def test_gpu_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    assert runner.gpu_env("cuda", "M") == ()
    assert runner.gpu_env("cuda:1", "M") == (("CUDA_VISIBLE_DEVICES", "1"),)


def test_child_environment_drops_the_workers_python(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", "/opt/sam-3d-body")
    monkeypatch.setenv("VIRTUAL_ENV", "/work/.venv")
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    env = runner.child_environment({"CUDA_VISIBLE_DEVICES": "1"})
    assert "PYTHONPATH" not in env and "VIRTUAL_ENV" not in env
    assert env["HF_HUB_OFFLINE"] == "1" and env["CUDA_VISIBLE_DEVICES"] == "1"


# ---- which commit a checkout is at ---------------------------------------------------------

SHA = "b5c765a0d89d789985e186d396315e7590887b94"


def test_git_commit_loose_packed_detached_and_gitdir(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    (repo / ".git" / "refs" / "heads").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    assert runner.git_commit(repo) is None
    (repo / ".git" / "packed-refs").write_text(f"# pack-refs\n{SHA} refs/heads/main\n")
    assert runner.git_commit(repo) == SHA
    (repo / ".git" / "refs" / "heads" / "main").write_text("1" * 40 + "\n")
    assert runner.git_commit(repo) == "1" * 40
    (repo / ".git" / "HEAD").write_text(SHA + "\n")
    assert runner.git_commit(repo) == SHA
    sub = tmp_path / "submodule"
    sub.mkdir()
    (sub / ".git").write_text("gitdir: ../repo/.git\n")
    assert runner.git_commit(sub) == SHA
    assert runner.git_commit(tmp_path / "nowhere") is None
    assert "the pinned commit" in runner.commit_note(repo, SHA)
    assert "NOT the pinned" in runner.commit_note(sub, "2" * 40)


# ---- the child process and its failures ----------------------------------------------------


def spec(python: Path | str, backend: str = "segman") -> runner.ChildSpec:
    return runner.ChildSpec(model="Model X", backend=backend, python=str(python))


def test_missing_interpreter(tmp_path: Path) -> None:
    with pytest.raises(BackendUnavailableError, match="interpreter was not found"):
        runner.ModelProcess(spec(tmp_path / "envs" / "segman" / "bin" / "python"))


def test_child_that_dies_while_loading(tmp_path: Path) -> None:
    python = script(tmp_path, "echo 'libcudart.so.12: cannot open shared object' >&2; exit 3")
    with pytest.raises(BackendUnavailableError) as info:
        runner.ModelProcess(spec(python))
    assert "exited (status 3) while loading" in info.value.reason
    assert "libcudart.so.12" in info.value.reason


def test_child_that_hangs_is_stopped(tmp_path: Path) -> None:
    python = script(tmp_path, "exec sleep 30")
    with pytest.raises(BackendUnavailableError, match="took too long"):
        runner.ModelProcess(spec(python), load_timeout_s=0.5)


def test_unknown_handler_is_a_load_error() -> None:
    import sys

    with pytest.raises(BackendUnavailableError, match="could not be loaded: KeyError"):
        runner.ModelProcess(spec(sys.executable, backend="nonexistent"))


def test_shared_process_is_reused_and_restarted(tmp_path: Path) -> None:
    import sys

    repo = Path(__file__).resolve().parents[1] / "fake_upstream" / "SegMAN"
    cfg = tmp_path / "c.py"
    cfg.write_text("")
    s = runner.ChildSpec(
        model="SegMAN",
        backend="segman",
        python=sys.executable,
        options=(
            ("checkpoint_path", str(cfg)),
            ("config_path", str(cfg)),
            ("device", "cuda:0"),
            ("repo_path", str(repo)),
        ),
    )
    first = runner.shared_process(s)
    assert runner.shared_process(s) is first
    reply, out = first.call("segment", {"bgr": np.zeros((4, 4, 3), np.uint8)})
    assert reply["ok"] and out["mask"].shape == (4, 4)
    first._proc.kill()
    first._proc.wait()
    assert not first.alive
    with pytest.raises(BackendUnavailableError, match="has stopped"):
        first.call("segment", {"bgr": np.zeros((4, 4, 3), np.uint8)})
    second = runner.shared_process(s)
    assert second is not first and second.alive
    assert os.path.exists(s.python)
