"""Reference files (``.bbtref``, ``worker.pipeline.reference.fileformat``) in and out of the
web app, so a clinic network can share one healthy reference.

An imported file is validated by the reader (format tag, arrays without pickles, content hash)
before anything is stored, becomes a ``ready`` version under its own version name (scores name
it), and is refused when it is synthetic and the admin did not say so: a synthetic reference is
stored labelled SYNTHETIC and, like every synthetic reference, can never become the active
one while the clinic has real patients. A file that carries its healthy-angle sample gets it
written beside it (as a build does), so reports against it draw exact healthy boxes.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import storage
from app.models import ReferenceSet, RefStatus, User
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.reference import HEALTHY_ANGLES, Reference, load_reference
from worker.pipeline.reference.fileformat import write_healthy_angles

SUFFIX = ".bbtref"
MAX_BYTES = 512 * 1024 * 1024  # a 48-subject reference is tens of MB


class ReferenceFileError(ValueError):
    """A reference file was refused; the message says why, in plain language."""


def export_name(ref: ReferenceSet) -> str:
    """The download's file name, e.g. ``R002-20261215.bbtref``."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in ref.version)
    return f"{safe}{SUFFIX}"


def export_path(ref: ReferenceSet) -> Path | None:
    """The stored reference file of a built version, or None."""
    if not ref.artifact_path:
        return None
    path = storage.media_path(ref.artifact_path)
    return path if path.is_file() else None


def is_synthetic(model: Reference) -> bool:
    """The file says it is synthetic, or any of its members is."""
    return bool(model.synthetic) or any(m.synthetic for m in model.members)


def validate(path: Path, *, marked_synthetic: bool) -> Reference:
    """Read and check an uploaded file.

    Raises:
        ReferenceFileError: not a readable reference file, or synthetic and not marked so.
    """
    try:
        model = load_reference(path)
    except (InvalidReferenceError, FileNotFoundError) as exc:
        raise ReferenceFileError(str(exc).replace(path.name, "The file")) from None
    if is_synthetic(model) and not marked_synthetic:
        raise ReferenceFileError(
            f"Reference {model.version} in this file is SYNTHETIC (built from generated data, "
            "not real people). Import it only for demonstration, with “this is a synthetic "
            "reference” ticked; it can then never be used for real patients."
        )
    return model


def import_file(
    session: Session, *, path: Path, user: User | None, filename: str, marked_synthetic: bool
) -> ReferenceSet:
    """Validate ``path`` and store it as a ``ready`` reference version (flushed, not
    committed); the caller records the audit event and commits.

    Raises:
        ReferenceFileError: see ``validate``; or this reference (or another one with its version
            name) is already here.
    """
    model = validate(path, marked_synthetic=marked_synthetic)
    same = session.scalar(
        select(ReferenceSet).where(ReferenceSet.content_hash == model.content_hash)
    )
    if same is not None:
        raise ReferenceFileError(f"This reference is already here, as version {same.version}.")
    if session.scalar(select(ReferenceSet.id).where(ReferenceSet.version == model.version)):
        raise ReferenceFileError(
            f"Another reference is already called {model.version}; versions are never reused "
            "(every score names its version)."
        )
    out_dir = storage.reference_dir(model.version)
    if out_dir.exists():
        raise ReferenceFileError(f"A folder for version {model.version} already exists in storage.")
    out_dir.mkdir(parents=True)
    target = out_dir / storage.REFERENCE_FILE
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    shutil.copyfile(path, tmp)
    os.replace(tmp, target)
    if model.healthy_angle_sample is not None:
        # Beside the file, as a build writes it: the report's healthy boxes are then exact.
        write_healthy_angles(out_dir / HEALTHY_ANGLES, model.healthy_angle_sample)
    ratio = np.asarray(model.explained_variance_ratio, dtype=float).ravel().tolist()
    row = ReferenceSet(
        version=model.version,
        status=RefStatus.ready.value,
        progress=1.0,
        params={**asdict(model.params), "imported": {"file": filename[:200],
                                                     "built": model.created_at,
                                                     "software": model.software_version}},
        artifact_path=storage.stored_path(target),
        baseline_b=float(model.B) if np.isfinite(model.B) else None,
        n_subjects=len(model.subjects),
        n_frames=len(np.asarray(model.healthy_umap)),
        explained_variance={"ratio": [round(v, 5) for v in ratio]},
        content_hash=str(model.content_hash),
        synthetic=is_synthetic(model) or marked_synthetic,
        created_by_id=user.id if user else None,
    )  # fmt: skip
    session.add(row)
    session.flush()
    return row
