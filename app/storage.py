"""Where the app keeps files: the media root and its folder layout, in one place.

    <media root>/videos/<sha256>-<id><ext>  uploaded recordings (one file per recording, so
                                            deleting one never removes another's video)
    <media root>/analyses/<recording id>/   one analysis folder per recording (pipeline format)
    <media root>/references/<version>/      one healthy reference version
    <media root>/tmp/                       uploads being received

Rows store paths relative to the media root, so a media folder can move with its database.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from app.config import Settings, get_settings

VIDEOS = "videos"
ANALYSES = "analyses"
REFERENCES = "references"
REFERENCE_FILE = "reference"  # the .bbtref inside a reference version's folder


def media_root(settings: Settings | None = None) -> Path:
    return (settings or get_settings()).media_root


def media_path(rel: str | Path, settings: Settings | None = None) -> Path:
    """The absolute path of a stored path (relative to the media root, or already absolute)."""
    p = Path(rel)
    return p if p.is_absolute() else media_root(settings) / p


def stored_path(path: Path, settings: Settings | None = None) -> str:
    """How a row stores ``path``: relative to the media root when under it, else absolute."""
    root = media_root(settings)
    resolved = path.resolve()
    return str(resolved.relative_to(root)) if resolved.is_relative_to(root) else str(resolved)


def video_path(
    sha256: str, recording_id: int, suffix: str, settings: Settings | None = None
) -> Path:
    return media_root(settings) / VIDEOS / f"{sha256}-{recording_id}{suffix}"


def analysis_dir(recording_id: int, settings: Settings | None = None) -> Path:
    return media_root(settings) / ANALYSES / str(recording_id)


def analysis_work_dir(recording_id: int, settings: Settings | None = None) -> Path:
    """A private folder beside the final one, swapped in with ``os.replace`` when complete."""
    final = analysis_dir(recording_id, settings)
    return final.with_name(f"{recording_id}.tmp-{os.getpid()}-{threading.get_ident()}")


def reference_dir(version: str, settings: Settings | None = None) -> Path:
    return media_root(settings) / REFERENCES / version
