"""Healthy reference models, loaded once per process (keyed by path and mtime) for scoring and
views."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from app.storage import media_path

if TYPE_CHECKING:
    from worker.pipeline.reference import Reference


@lru_cache(maxsize=4)
def _load(path: str, _mtime: float) -> Reference:
    from worker.pipeline import reference

    return reference.load_reference(path)


def load_reference(path: str | Path) -> Reference:
    """The reference at ``path`` (relative to the media root, or absolute); reloaded when the
    file changes. Raises OSError/ValueError for a missing or corrupt file."""
    p = media_path(path)
    return _load(str(p), p.stat().st_mtime if p.exists() else 0.0)
