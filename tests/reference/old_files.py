"""Reference files as older versions of BBT Vision wrote them (for backward-compatibility
tests). SYNTHETIC DATA: the references passed in are built from synthetic recordings."""

from __future__ import annotations

import zipfile
from dataclasses import replace
from pathlib import Path

from worker.pipeline.reference import Reference, fileformat


def without_angle_sample(ref: Reference) -> Reference:
    """``ref`` as written before files carried ``healthy_angle_sample`` (re-hashed over the
    arrays such a file holds, exactly as the old writer hashed them)."""
    old = replace(ref, healthy_angle_sample=None)
    meta = fileformat._ref_metadata(old)
    arrays = fileformat.stored_arrays(old)
    assert "healthy_angle_sample" not in arrays
    return fileformat.assemble(meta, arrays, fileformat.content_hash(meta, arrays))


def without_member(path: Path, member: str, out: Path) -> Path:
    """A copy of the reference file ``path`` with one stored array (``member``, e.g.
    ``"healthy_phase.npy"``) cut out and nothing else changed: an edit the hash must catch."""
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            if item.filename != member:
                zout.writestr(item.filename, zin.read(item.filename))
    return out
