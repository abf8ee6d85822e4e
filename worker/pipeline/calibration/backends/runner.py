"""Run a GPU model in its own interpreter: start ``child.py`` there and trade frames for results.

The adapters (``segman``, ``sam3d_objects``) describe the child (``ChildSpec``: which handler,
which Python, which options) and call ``shared_process(spec).call(op, arrays)``. A process is
started once per spec and reused by later calibrations in the same worker (loading a model
takes tens of seconds); ``close_all`` (also at exit) stops them. Every failure -- the
interpreter missing, the model failing to load, a crash or a timeout -- is a
``BackendUnavailableError`` naming the model and quoting the child's last stderr lines.

Also here, shared by the three GPU adapters: the device rule (``gpu_index``,
``visible_devices``) and ``git_commit`` (which upstream commit a checkout is at).
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import json
import logging
import os
import re
import selectors
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from worker.pipeline.calibration.backends.child import HEADER, Arrays, decode, encode
from worker.pipeline.errors import BackendUnavailableError

log = logging.getLogger(__name__)

CHILD_SCRIPT = Path(__file__).with_name("child.py")
# Variables of the worker's own interpreter that must not leak into another environment.
_PYTHON_VARS = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "PYTHONSAFEPATH")


# ---- the device rule -----------------------------------------------------------------------


def gpu_index(device: str, model: str) -> int:
    """The GPU number in ``"cuda"`` / ``"cuda:N"``; anything else is refused.

    The three models run on CUDA only (SAM 3D Body moves every batch to ``"cuda"``, SegMAN's
    kernels and SAM 3D Objects' renderers are CUDA-only), so ``"cpu"`` is refused too.

    Example:
        >>> gpu_index("cuda:1", "SegMAN")
        1
    """
    match = re.fullmatch(r"cuda(?::(\d+))?", str(device).strip())
    if match is None:
        raise BackendUnavailableError(
            f"{model} runs on a CUDA GPU only: the device must be 'cuda' or 'cuda:N' "
            f"(BBT_GPU_DEVICE), not {device!r}."
        )
    return int(match.group(1) or 0)


def visible_devices(index: int, current: str | None) -> str | None:
    """CUDA_VISIBLE_DEVICES that makes the worker's GPU ``index`` the process's device 0.

    Args:
        index: GPU number as the worker sees it (``cuda:N``).
        current: the worker's own CUDA_VISIBLE_DEVICES, if set.

    Returns:
        The value to set, or None when nothing needs to change (GPU 0).

    Example:
        >>> visible_devices(1, None), visible_devices(1, "4,6"), visible_devices(0, "4,6")
        ('1', '6', None)
    """
    if index == 0:
        return None
    ids = [s.strip() for s in (current or "").split(",") if s.strip()]
    if not ids:
        return str(index)
    if index >= len(ids):
        raise BackendUnavailableError(
            f"GPU cuda:{index} was asked for, but CUDA_VISIBLE_DEVICES={current!r} shows only "
            f"{len(ids)} GPU(s)."
        )
    return ids[index]


def worker_visible_devices() -> str | None:
    """The worker's CUDA_VISIBLE_DEVICES (CUDA's own process setting, not app configuration)."""
    return os.environ.get("CUDA_VISIBLE_DEVICES")


def gpu_env(device: str, model: str) -> tuple[tuple[str, str], ...]:
    """Environment for a child that should use the worker's GPU ``device`` as its ``cuda:0``."""
    visible = visible_devices(gpu_index(device, model), worker_visible_devices())
    return (("CUDA_VISIBLE_DEVICES", visible),) if visible is not None else ()


# ---- which upstream commit a checkout is at ------------------------------------------------


def git_commit(root: str | Path) -> str | None:
    """The commit a git checkout is at, read from its ``.git`` (no git needed); None if unknown."""
    git = Path(root) / ".git"
    try:
        if git.is_file():  # a submodule or worktree: "gitdir: <path>"
            git = (Path(root) / git.read_text().split(":", 1)[1].strip()).resolve()
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head if re.fullmatch(r"[0-9a-f]{40}", head) else None
        ref = head.split(":", 1)[1].strip()
        loose = git / ref
        if loose.is_file():
            return loose.read_text().strip()
        packed = git / "packed-refs"
        for line in packed.read_text().splitlines() if packed.is_file() else []:
            parts = line.split()
            if len(parts) == 2 and parts[1] == ref:
                return parts[0]
    except OSError:
        return None
    return None


def commit_note(root: str | Path | None, pinned: str) -> str:
    """``"<root> @ <commit> (the pinned commit)"`` or a warning that it is another one."""
    if root is None:
        return "checkout not found"
    commit = git_commit(root)
    if commit is None:
        return f"{root} (commit unknown: not a git checkout; pinned {pinned[:12]})"
    same = "the pinned commit" if commit == pinned else f"NOT the pinned {pinned[:12]}"
    return f"{root} @ {commit[:12]} ({same})"


# ---- the child process ---------------------------------------------------------------------


@dataclass(frozen=True)
class ChildSpec:
    """What to run: ``child.py``'s handler ``backend`` under ``python`` with ``options``.

    Attributes:
        model: the model's name for messages ("SegMAN").
        backend: the handler name in ``child.HANDLERS``.
        python: the model environment's interpreter.
        options: JSON-serialisable handler options, as sorted (key, value) pairs.
        env: extra environment variables for the child, as sorted pairs.
    """

    model: str
    backend: str
    python: str
    options: tuple[tuple[str, Any], ...] = ()
    env: tuple[tuple[str, str], ...] = ()


def child_environment(extra: dict[str, str]) -> dict[str, str]:
    """The worker's environment minus its own Python settings, plus ``extra``.

    Models never download at run time: ``HF_HUB_OFFLINE=1`` unless the worker sets it itself.
    """
    env = {k: v for k, v in os.environ.items() if k not in _PYTHON_VARS}
    env.setdefault("HF_HUB_OFFLINE", "1")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


class ModelProcess:
    """One running child: loads the model on start, then answers ``call`` requests in turn.

    Args:
        spec: what to run.
        load_timeout_s: how long loading may take before the child is killed.
        call_timeout_s: how long one request may take.

    Raises:
        BackendUnavailableError: the interpreter is missing, or the model did not load.
    """

    def __init__(
        self, spec: ChildSpec, load_timeout_s: float = 900.0, call_timeout_s: float = 600.0
    ) -> None:
        self.spec = spec
        self._call_timeout = call_timeout_s
        self._lock = threading.Lock()
        self._stderr: collections.deque[str] = collections.deque(maxlen=30)
        python = Path(spec.python)
        if not (python.is_file() and os.access(python, os.X_OK)):
            raise BackendUnavailableError(
                f"{spec.model} runs in its own Python environment, and its interpreter was not "
                f"found at {spec.python!r}: create that environment (README, 'GPU backends') "
                "and configure its python path."
            )
        argv = [str(python), "-u", str(CHILD_SCRIPT), spec.backend, json.dumps(dict(spec.options))]
        log.info("starting %s: %s", spec.model, " ".join(argv[:4]))
        self._proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=child_environment(dict(spec.env)),
            close_fds=True,
        )
        self._drain = threading.Thread(target=self._read_stderr, daemon=True,
                                       name=f"{spec.backend}-stderr")  # fmt: skip
        self._drain.start()
        try:
            meta, _ = self._receive(load_timeout_s, "loading")
        except BaseException:
            self.close()
            raise
        if not meta.get("ok"):
            self.close()
            raise BackendUnavailableError(
                f"{spec.model} could not be loaded: {meta.get('error')}{self._tail()}"
            )
        self.info: dict[str, Any] = dict(meta.get("info") or {})
        log.info("%s ready: %s", spec.model, self.info)

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def call(self, op: str, arrays: Arrays, **meta: Any) -> tuple[dict[str, Any], Arrays]:
        """Send one request; returns the reply's (meta, arrays)."""
        with self._lock:
            if not self.alive:
                raise BackendUnavailableError(
                    f"{self.spec.model} has stopped (exit status {self._proc.returncode})"
                    f"{self._tail()}"
                )
            self._send({"op": op, **meta}, arrays)
            reply, out = self._receive(self._call_timeout, op)
        if not reply.get("ok"):
            raise BackendUnavailableError(
                f"{self.spec.model} failed on {op!r}: {reply.get('error')}{self._tail()}"
            )
        return reply, out

    def close(self, timeout_s: float = 10.0) -> None:
        """Ask the child to stop, kill it if it does not, and release its pipes."""
        proc = self._proc
        if proc.poll() is None:
            with contextlib.suppress(BackendUnavailableError):
                self._send({"op": "exit"}, {})
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                stream.close()
        self._drain.join(timeout=timeout_s)
        if proc.stderr is not None:
            proc.stderr.close()

    # ---- internals ----------------------------------------------------------------------

    def _read_stderr(self) -> None:
        stream = self._proc.stderr
        assert stream is not None
        for raw in iter(stream.readline, b""):
            line = raw.decode(errors="replace").rstrip()
            self._stderr.append(line)
            log.debug("%s: %s", self.spec.backend, line)

    def _tail(self) -> str:
        time.sleep(0.05)  # let the drain thread catch the child's last words
        lines = [line for line in self._stderr if line.strip()][-8:]
        return (" -- its last output: " + " | ".join(lines)) if lines else ""

    def _send(self, meta: dict[str, Any], arrays: Arrays) -> None:
        stdin = self._proc.stdin
        assert stdin is not None
        payload = encode(meta, arrays)
        try:
            stdin.write(HEADER.pack(len(payload)))
            stdin.write(payload)
            stdin.flush()
        except (BrokenPipeError, ValueError, OSError) as exc:
            raise BackendUnavailableError(
                f"{self.spec.model} stopped before it could be sent {meta.get('op')!r}"
                f"{self._tail()}"
            ) from exc

    def _receive(self, timeout_s: float, what: str) -> tuple[dict[str, Any], Arrays]:
        stdout = self._proc.stdout
        assert stdout is not None
        deadline = time.monotonic() + timeout_s
        head = self._read_exact(stdout, HEADER.size, deadline, what)
        (size,) = HEADER.unpack(head)
        return decode(self._read_exact(stdout, size, deadline, what))

    def _read_exact(self, stream: IO[bytes], n: int, deadline: float, what: str) -> bytes:
        chunks: list[bytes] = []
        got = 0
        fd = stream.fileno()
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while got < n:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(timeout=left):
                    self._proc.kill()
                    raise BackendUnavailableError(
                        f"{self.spec.model} took too long ({what}) and was stopped{self._tail()}"
                    )
                chunk = os.read(fd, min(n - got, 1 << 20))
                if not chunk:
                    try:
                        code = self._proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        self._proc.kill()
                        code = self._proc.wait()
                    raise BackendUnavailableError(
                        f"{self.spec.model} exited (status {code}) while {what}{self._tail()}"
                    )
                chunks.append(chunk)
                got += len(chunk)
        return b"".join(chunks)


_PROCESSES: dict[ChildSpec, ModelProcess] = {}
_PROCESSES_LOCK = threading.Lock()


def shared_process(spec: ChildSpec, load_timeout_s: float = 900.0) -> ModelProcess:
    """The running child for ``spec``, started (model loaded) on first use or after a crash."""
    with _PROCESSES_LOCK:
        proc = _PROCESSES.get(spec)
        if proc is not None and proc.alive:
            return proc
        if proc is not None:
            proc.close()
        proc = ModelProcess(spec, load_timeout_s=load_timeout_s)
        _PROCESSES[spec] = proc
        return proc


def close_all() -> None:
    """Stop every shared child (tests; also registered to run at exit)."""
    with _PROCESSES_LOCK:
        procs = list(_PROCESSES.values())
        _PROCESSES.clear()
    for proc in procs:
        proc.close()


atexit.register(close_all)
