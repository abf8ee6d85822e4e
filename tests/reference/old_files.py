"""Reference files as older versions of BBT Vision wrote them (for backward-compatibility
tests). SYNTHETIC DATA: the references passed in are built from synthetic recordings."""

from __future__ import annotations

from dataclasses import replace

from worker.pipeline.reference import Reference, fileformat


def without_angle_sample(ref: Reference) -> Reference:
    """``ref`` as written before files carried ``healthy_angle_sample`` (re-hashed over the
    arrays such a file holds, exactly as the old writer hashed them)."""
    old = replace(ref, healthy_angle_sample=None)
    meta = fileformat._ref_metadata(old)
    arrays = fileformat.stored_arrays(old)
    assert "healthy_angle_sample" not in arrays
    return fileformat.assemble(meta, arrays, fileformat.content_hash(meta, arrays))
