"""A reference version on disk: one zip file plus its healthy-angle sample beside it.

The reference file (``save_reference``) holds ``meta.json`` (format tag, version, parameters,
members, B, hashes, provenance) and one ``.npy`` per array of ``ARRAYS`` (read with
``allow_pickle=False``, so loading never executes code from the file). ``content_hash`` is the
SHA-256 of the canonical metadata and every array; ``load_reference`` recomputes it and refuses
a file that does not match.

``healthy_angle_sample`` (optional, ``angle_sample``) is an evenly strided subsample of the
healthy frames' raw angles, for the report's healthy boxes; a file written before it existed
lacks it and keeps its hash. ``HEALTHY_ANGLES`` (``save_healthy_angles``), beside the file, holds
the same sample for quick reading; it is not part of the hash.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import zipfile
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.artifacts import AngleTable
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.kinematics import N_ANGLES
from worker.pipeline.reference.model import MemberRecording, Reference, ReferenceParams

log = logging.getLogger(__name__)

FORMAT = "bbt-reference/1"
HEALTHY_ANGLES = "healthy_angles.npz"
# The Reference attributes stored as arrays, in file order.
ARRAYS = (
    "pca_mean",
    "pca_components",
    "explained_variance",
    "explained_variance_ratio",
    "healthy_features",
    "healthy_subject",
    "healthy_recording",
    "healthy_frame_index",
    "healthy_frame_distance",
    "healthy_scores",
    "umap_fit_rows",
    "healthy_umap",
    "umap_ab",
)
# Stored only when present (a reference built before phases existed lacks them; its content
# hash, over the arrays it has, is unchanged).
OPTIONAL_ARRAYS = ("healthy_phase", "healthy_phase_distance", "healthy_angle_sample")
# The healthy-angle sample's size: 20,000 frames x 18 float32 = 1.4 MB (a 48-subject reference's
# features are ~6 MB). On a synthetic 48 subjects x 60 s set (62,174 frames) its percentiles are
# within 0.22 deg (1.5 % of an angle's SD) of all frames'; 5,000 frames would be 0.77 deg.
SAMPLE_MAX_FRAMES = 20_000


def angle_sample(values: np.ndarray, max_frames: int = SAMPLE_MAX_FRAMES) -> np.ndarray:
    """The healthy-angle sample of (N, 18) degrees: all rows, or ``max_frames`` evenly strided.

    Strided (not random) so it is reproducible and every recording and phase is present.

    Returns:
        (n <= max_frames, 18) float32 degrees, in the order of ``values``.
    """
    values = np.asarray(values)
    if max_frames > 0 and len(values) > max_frames:
        values = values[np.unique(np.linspace(0, len(values) - 1, max_frames).round().astype(int))]
    return np.ascontiguousarray(values, dtype=np.float32)


def metadata(
    *,
    version: str,
    params: ReferenceParams,
    members: Sequence[MemberRecording],
    excluded: Sequence[tuple[str, str]],
    B: float,
    subjects: Sequence[str],
    created_at: str,
    software_version: str,
    synthetic: bool,
    filtering: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON metadata of a reference (``meta.json`` without its content hash).

    ``filtering`` (the members' filter settings) is left out when None, so a reference written
    before settings were stored keeps its content hash.
    """
    extra = {} if filtering is None else {"filtering": dict(filtering)}
    return {
        "format": FORMAT,
        "version": version,
        "params": asdict(params),
        "members": [asdict(m) for m in members],
        "excluded": [list(e) for e in excluded],
        "B": B,
        "subjects": list(subjects),
        "created_at": created_at,
        "software_version": software_version,
        "synthetic": synthetic,
        **extra,
    }


def _ref_metadata(ref: Reference) -> dict[str, Any]:
    return metadata(
        version=ref.version,
        params=ref.params,
        members=ref.members,
        excluded=ref.excluded,
        B=ref.B,
        subjects=ref.subjects,
        created_at=ref.created_at,
        software_version=ref.software_version,
        synthetic=ref.synthetic,
        filtering=ref.filtering,
    )


def assemble(meta: dict[str, Any], arrays: dict[str, np.ndarray], digest: str) -> Reference:
    """The Reference of ``metadata`` + ``ARRAYS`` (+ any ``OPTIONAL_ARRAYS``; copied, made
    read-only) + its hash."""
    sample = arrays.get("healthy_angle_sample")
    if sample is not None and (np.ndim(sample) != 2 or np.shape(sample)[1] != N_ANGLES):
        raise ValueError(f"healthy_angle_sample must be (n, {N_ANGLES}), got {np.shape(sample)}")
    frozen: dict[str, Any] = {}
    for name in ARRAYS + tuple(n for n in OPTIONAL_ARRAYS if arrays.get(n) is not None):
        a = np.array(arrays[name], copy=True)
        a.setflags(write=False)
        frozen[name] = a
    return Reference(
        version=str(meta["version"]),
        params=ReferenceParams(**meta["params"]),
        members=tuple(MemberRecording(**m) for m in meta["members"]),
        excluded=tuple((str(r), str(w)) for r, w in meta["excluded"]),
        B=float(meta["B"]),
        subjects=tuple(meta["subjects"]),
        content_hash=digest,
        created_at=str(meta["created_at"]),
        software_version=str(meta["software_version"]),
        synthetic=bool(meta["synthetic"]),
        filtering=meta.get("filtering"),
        **frozen,
    )


def stored_arrays(ref: Reference) -> dict[str, np.ndarray]:
    """The arrays of ``ref`` that its file holds (and its hash covers), by name."""
    arrays = {name: getattr(ref, name) for name in ARRAYS}
    arrays.update({n: getattr(ref, n) for n in OPTIONAL_ARRAYS if getattr(ref, n) is not None})
    return arrays


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _canonical(meta: dict[str, Any]) -> bytes:
    return json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()


def content_hash(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 hex of the canonical metadata (any "content_hash" key ignored) and the arrays."""
    h = hashlib.sha256(_canonical({k: v for k, v in meta.items() if k != "content_hash"}))
    for name in sorted(arrays):
        h.update(name.encode() + b"\0")
        h.update(_npy_bytes(np.asarray(arrays[name])))
    return h.hexdigest()


def save_reference(ref: Reference, path: str | Path) -> None:
    """Write ``ref`` as one file. A reference version is immutable: refuses an existing path.

    Raises:
        InvalidReferenceError: the path exists, or ``ref`` no longer matches its content hash.
    """
    path = Path(path)
    if path.exists():
        raise InvalidReferenceError(
            f"{path} already exists; reference versions are immutable, choose a new file."
        )
    meta = _ref_metadata(ref)
    arrays = stored_arrays(ref)
    if content_hash(meta, arrays) != ref.content_hash:
        raise InvalidReferenceError("This reference does not match its own content hash.")
    meta["content_hash"] = ref.content_hash
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written beside the target and renamed, so a reader never sees half a file.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(_entry("meta.json"), json.dumps(meta, indent=1, sort_keys=True))
            for name, a in arrays.items():
                zf.writestr(_entry(f"{name}.npy"), _npy_bytes(a))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _entry(name: str) -> zipfile.ZipInfo:
    # A fixed timestamp: the same reference always gives the same bytes.
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def load_reference(path: str | Path) -> Reference:
    """Read a reference file and verify its content hash.

    Raises:
        FileNotFoundError: no such file.
        InvalidReferenceError: not a BBT Vision reference, an unknown format version, or
            content that does not match its hash (corrupted or edited).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"No reference file at {path}.")
    foreign = InvalidReferenceError(f"{path.name} is not a BBT Vision reference file.")
    try:
        with zipfile.ZipFile(path) as zf:
            meta = json.loads(zf.read("meta.json"))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise foreign
            present = set(zf.namelist())
            names = ARRAYS + tuple(n for n in OPTIONAL_ARRAYS if f"{n}.npy" in present)
            arrays = {
                name: np.load(io.BytesIO(zf.read(f"{name}.npy")), allow_pickle=False)
                for name in names
            }
    except InvalidReferenceError:
        raise
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as exc:
        log.info("reference %s unreadable: %s", path, exc)
        raise InvalidReferenceError(
            f"{path.name} is not a readable BBT Vision reference file (corrupted or foreign)."
        ) from None
    stored = meta.pop("content_hash", None)
    if stored != content_hash(meta, arrays):
        raise InvalidReferenceError(
            f"{path.name} does not match its content hash: the file is corrupted or was edited. "
            "Rebuild the reference or restore the original file."
        )
    try:
        return assemble(meta, arrays, str(stored))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidReferenceError(f"{path.name} has an unexpected layout ({exc}).") from None


def save_healthy_angles(
    path: str | Path, tables: Sequence[AngleTable], max_frames: int = SAMPLE_MAX_FRAMES
) -> None:
    """Write a subsample of the healthy set's raw angles, for the report's distributions.

    Args:
        path: the .npz to write (``HEALTHY_ANGLES`` beside the reference file).
        tables: the members' angle tables; values (T, 18) degrees, valid (T,) bool.
        max_frames: at most this many valid, finite frames, evenly strided (``angle_sample``;
            the build's ``healthy_angle_sample`` when no member was left out).

    The file holds one array ``values``: (n ≤ max_frames, 18) float32 degrees.
    """
    vals = [
        np.asarray(t.values, dtype=float)[np.asarray(t.valid, dtype=bool)] for t in tables
        if len(t.values)
    ]  # fmt: skip
    allv = np.concatenate(vals) if vals else np.zeros((0, N_ANGLES))
    write_healthy_angles(path, angle_sample(allv[np.isfinite(allv).all(axis=1)], max_frames))


def write_healthy_angles(path: str | Path, values: np.ndarray) -> None:
    """Write a healthy-angle sample ((n, 18) degrees, e.g. ``Reference.healthy_angle_sample``)
    as ``HEALTHY_ANGLES``' one array ``values``, float32."""
    np.savez_compressed(path, values=np.asarray(values, dtype=np.float32))


def load_healthy_angles(path: str | Path) -> np.ndarray:
    """Read ``save_healthy_angles``' sample back.

    Returns:
        (n, 18) float32 degrees, ``kinematics.ANGLE_NAMES`` order.

    Raises:
        FileNotFoundError: no such file.
        InvalidReferenceError: not a healthy-angle sample (no (n, 18) ``values`` array).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"No healthy-angle sample at {path}.")
    bad = f"{path.name} is not a healthy-angle sample"
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise InvalidReferenceError(f"{bad} (not an .npz file).")
        with data as npz:
            values = np.asarray(npz["values"])
    except InvalidReferenceError:
        raise
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InvalidReferenceError(f"{bad} ({exc}).") from None
    if values.ndim != 2 or values.shape[1] != N_ANGLES:
        raise InvalidReferenceError(
            f"{path.name}: healthy angles must be (n, {N_ANGLES}), got {values.shape}."
        )
    return values
