"""The script a GPU model's own interpreter runs: load the model once, then answer frames.

SegMAN and SAM 3D Objects pin Python and torch versions the project cannot import (SegMAN:
Python 3.10, torch 2.1.2, mmcv-full < 1.8; SAM 3D Objects: Python 3.11, torch 2.5.1, pytorch3d,
kaolin). So ``runner.ModelProcess`` starts this file with *their* interpreter::

    /opt/envs/segman/bin/python child.py segman '{"config_path": ..., "device": "cuda:0"}'

and talks to it over its stdin/stdout. This module therefore imports only the standard library
and numpy at the top (both environments have them); the upstream packages are imported inside
the handlers. The parent imports the same module for the message format.

Messages, both ways: an 8-byte little-endian length, then an uncompressed ``.npz`` holding the
arrays and a ``__meta__`` entry (UTF-8 JSON as uint8). Arrays are read back with
``allow_pickle=False``. After loading, the child sends ``{"ok": true, "ready": true, "info":
{...}}`` or ``{"ok": false, "stage": "load", "error": "..."}``; each request ``{"op": ...}``
gets ``{"ok": true, ...}`` or ``{"ok": false, ...}``; ``{"op": "exit"}`` or end of input stops
it. Anything upstream prints goes to stderr (the protocol owns the real stdout).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import os
import struct
import sys
import traceback
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

HEADER = struct.Struct("<Q")
META = "__meta__"
Arrays = dict[str, np.ndarray]


# ---- the message format (used by both sides) --------------------------------------------


def encode(meta: dict[str, Any], arrays: Arrays | None = None) -> bytes:
    """One message payload: ``meta`` (JSON-serialisable) and named arrays, as .npz bytes."""
    buf = io.BytesIO()
    raw = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(buf, **{META: raw}, **(arrays or {}))
    return buf.getvalue()


def decode(payload: bytes) -> tuple[dict[str, Any], Arrays]:
    """Inverse of ``encode``; never unpickles."""
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    meta = json.loads(arrays.pop(META).tobytes().decode())
    return meta, arrays


def write_message(stream: BinaryIO, meta: dict[str, Any], arrays: Arrays | None = None) -> None:
    payload = encode(meta, arrays)
    stream.write(HEADER.pack(len(payload)))
    stream.write(payload)
    stream.flush()


def read_message(stream: BinaryIO) -> tuple[dict[str, Any], Arrays] | None:
    """The next message, or None at end of input."""
    head = stream.read(HEADER.size)
    if len(head) < HEADER.size:
        return None
    (size,) = HEADER.unpack(head)
    payload = stream.read(size)
    if len(payload) < size:
        return None
    return decode(payload)


# ---- child side ----------------------------------------------------------------------------


class UpstreamError(Exception):
    """A known way for the upstream model to fail, already phrased for the user."""


def _describe(exc: BaseException) -> str:
    if isinstance(exc, UpstreamError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}".rstrip(": ")


def _cuda_facts(device: str) -> dict[str, Any]:
    """Check the GPU when upstream imported torch (fakes in tests do not); report what is used."""
    torch = sys.modules.get("torch")
    facts: dict[str, Any] = {
        "device": device,
        "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"),
    }
    if torch is None:
        return facts
    facts["torch"] = str(torch.__version__)
    facts["torch_cuda"] = str(getattr(torch.version, "cuda", None))
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UpstreamError(
                f"no CUDA GPU is visible to this environment (torch {torch.__version__}, "
                f"CUDA_VISIBLE_DEVICES={os.environ.get('CUDA_VISIBLE_DEVICES')!r})"
            )
        facts["gpu"] = str(torch.cuda.get_device_name(0))
    return facts


def _numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):  # a torch tensor
        x = x.detach().float().cpu().numpy()
    return np.asarray(x)


def _patch_mmcv_scatter() -> bool:
    """mmcv-full 1.x hands ints to torch's ``_get_stream``, which wants a device since torch 2.1.

    SegMAN's README asks users to edit ``mmcv/parallel/_functions.py`` by hand for that; this
    applies the same change in memory (a no-op where mmcv or the function is absent).
    """
    try:
        functions = importlib.import_module("mmcv.parallel._functions")
        torch = importlib.import_module("torch")
    except ImportError:
        return False
    original = getattr(functions, "_get_stream", None)
    if original is None or getattr(original, "_bbt_patched", False):
        return False

    def get_stream(device: Any) -> Any:
        if isinstance(device, int):
            device = torch.device("cuda", device) if device >= 0 else torch.device("cpu")
        return original(device)

    get_stream._bbt_patched = True  # type: ignore[attr-defined]
    setattr(functions, "_get_stream", get_stream)  # noqa: B010
    return True


class SegmanHandler:
    """SegMAN through mmseg 0.x: ``init_segmentor`` once, ``inference_segmentor`` per frame.

    Options: ``config_path``, ``checkpoint_path``, ``device`` ("cuda:0" after the parent's
    CUDA_VISIBLE_DEVICES rule), ``repo_path`` (the SegMAN checkout; its ``segmentation/`` is
    put first on ``sys.path`` in case it was not ``pip install -e``-ed).
    """

    def __init__(self, options: dict[str, Any]) -> None:
        if options.get("repo_path"):
            sys.path.insert(0, str(Path(options["repo_path"]) / "segmentation"))
        try:
            api = importlib.import_module("mmseg.apis")
        except AssertionError as exc:  # mmseg/__init__.py asserts MMCV_MIN <= mmcv < MMCV_MAX
            raise UpstreamError(
                f"mmseg refused the installed mmcv ({exc}). SegMAN's mmseg 0.30 needs "
                "mmcv-full >= 1.3.13 and < 1.8.0 (1.7.2 built for torch 2.1 / CUDA 12.1)."
            ) from exc
        except (ImportError, OSError) as exc:
            raise UpstreamError(
                f"SegMAN's mmseg could not be imported ({type(exc).__name__}: {exc}); install "
                "SegMAN's segmentation/ package, natten and the selective-scan kernel in this "
                "environment."
            ) from exc
        device = str(options.get("device", "cuda:0"))
        self.info = {"backend": "segman", "python": sys.version.split()[0], **_cuda_facts(device)}
        mmseg = sys.modules.get("mmseg")
        mmcv = sys.modules.get("mmcv")
        self.info["mmseg"] = str(getattr(mmseg, "__version__", "?"))
        self.info["mmcv"] = str(getattr(mmcv, "__version__", "?"))
        self.info["mmcv_scatter_patched"] = _patch_mmcv_scatter()
        self.api = api
        self.model = api.init_segmentor(
            str(options["config_path"]), str(options["checkpoint_path"]), device=device
        )

    def call(self, op: str, meta: dict[str, Any], arrays: Arrays) -> tuple[dict[str, Any], Arrays]:
        if op != "segment":
            raise UpstreamError(f"unknown request {op!r}")
        result = self.api.inference_segmentor(self.model, arrays["bgr"])
        seg = result[0] if isinstance(result, list | tuple) else result
        return {}, {"mask": _numpy(seg).astype(np.int64)}


class Sam3dObjectsHandler:
    """SAM 3D Objects' point-map step only: ``Inference(...)._pipeline.compute_pointmap``.

    Upstream's ``Inference.__call__`` runs the whole generation (≥ 32 GB) and returns a point
    map downsampled for display (×0.5 above 1200 px, ×0.25 above 1900 px); the first step,
    ``compute_pointmap`` on the RGBA image, gives the full-resolution map (3, H, W) in PyTorch3D
    camera axes, which is all the calibration needs.

    Options: ``repo_path`` (the checkout: ``notebook/inference.py`` is imported from it),
    ``config_path`` (``checkpoints/<tag>/pipeline.yaml``), ``device``.
    """

    def __init__(self, options: dict[str, Any]) -> None:
        repo = Path(options["repo_path"]).resolve()
        notebook = repo / "notebook"
        sys.path[:0] = [str(notebook), str(repo)]
        # notebook/inference.py starts with CUDA_HOME = os.environ["CONDA_PREFIX"]: a KeyError
        # anywhere but an activated conda env. Point it at the CUDA toolkit instead.
        guarded = "CONDA_PREFIX" not in os.environ
        if guarded:
            cuda = os.environ.get("CUDA_HOME") or (
                "/usr/local/cuda" if Path("/usr/local/cuda").is_dir() else sys.prefix
            )
            os.environ["CONDA_PREFIX"] = cuda
        try:
            module = importlib.import_module("inference")
        except KeyError as exc:
            raise UpstreamError(
                f"SAM 3D Objects' notebook/inference.py needs the environment variable {exc}"
            ) from exc
        except (ImportError, AssertionError, OSError) as exc:
            raise UpstreamError(
                f"SAM 3D Objects could not be imported ({type(exc).__name__}: {exc}); install "
                "sam3d_objects with its [p3d] and [inference] extras in this environment."
            ) from exc
        where = Path(str(getattr(module, "__file__", ""))).resolve().parent
        if where != notebook:
            raise UpstreamError(
                f"'inference' was imported from {where}, not from {notebook}: another module of "
                "that name shadows SAM 3D Objects' notebook/inference.py."
            )
        device = str(options.get("device", "cuda"))
        self.info = {
            "backend": "sam3d_objects",
            "python": sys.version.split()[0],
            **_cuda_facts(device),
            "cuda_home": os.environ.get("CUDA_HOME"),
            "conda_prefix": os.environ["CONDA_PREFIX"] + (" (set by bbt)" if guarded else ""),
        }
        self.inference = module.Inference(str(options["config_path"]), compile=False)
        self.pipeline = self.inference._pipeline

    def call(self, op: str, meta: dict[str, Any], arrays: Arrays) -> tuple[dict[str, Any], Arrays]:
        if op != "pointmap":
            raise UpstreamError(f"unknown request {op!r}")
        # As upstream: Inference.__call__ merges the mask into alpha, run() merges again (a
        # no-op without a mask) and calls compute_pointmap inside ``with self.device``.
        rgba = self.inference.merge_mask_to_rgba(arrays["rgb"], arrays["mask"].astype(bool))
        if hasattr(self.pipeline, "merge_image_and_mask"):
            rgba = self.pipeline.merge_image_and_mask(rgba, None)
        torch = sys.modules.get("torch")
        no_grad = torch.no_grad() if torch is not None else contextlib.nullcontext()
        device: Any = getattr(self.pipeline, "device", None)
        on_device: Any = device if hasattr(device, "__enter__") else contextlib.nullcontext()
        with no_grad, on_device:
            out = self.pipeline.compute_pointmap(rgba)
        extras: Arrays = {}
        if out.get("intrinsics") is not None:
            extras["intrinsics"] = _numpy(out["intrinsics"]).astype(np.float32)
        return {"axes": "pytorch3d"}, {"pointmap": _numpy(out["pointmap"]).astype(np.float32),
                                       **extras}  # fmt: skip


HANDLERS: dict[str, type[SegmanHandler] | type[Sam3dObjectsHandler]] = {
    "segman": SegmanHandler,
    "sam3d_objects": Sam3dObjectsHandler,
}


def main(argv: list[str]) -> int:
    """``child.py BACKEND OPTIONS_JSON``: serve requests on stdin/stdout until told to stop."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # upstream's prints (Python or C) go to stderr, never into the protocol
    sys.stdout = sys.stderr
    stdin = sys.stdin.buffer
    backend, options = argv[0], json.loads(argv[1])
    try:
        handler = HANDLERS[backend](options)
    except BaseException as exc:
        traceback.print_exc()
        write_message(out, {"ok": False, "stage": "load", "error": _describe(exc)})
        return 1
    write_message(out, {"ok": True, "ready": True, "info": handler.info})
    while (message := read_message(stdin)) is not None:
        meta, arrays = message
        op = str(meta.get("op"))
        if op == "exit":
            break
        try:
            reply, reply_arrays = handler.call(op, meta, arrays)
        except Exception as exc:
            traceback.print_exc()
            write_message(out, {"ok": False, "stage": op, "error": _describe(exc)})
            continue
        write_message(out, {"ok": True, **reply}, reply_arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
