"""Fixtures shared by every test package."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# CI lays ../shared beside the clone; a user's fresh clone has none, and those tests skip.
MEDIA = Path(os.environ.get("BBT_MEDIA_DIR", ROOT.parent / "shared" / "media"))
MESSI = Path("/usr/share/doc/opencv-doc/examples/data/messi5.jpg")
ARTIFACTS = ROOT / "test-artifacts"

os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ log chatter
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "var" / "numba-cache"))


@pytest.fixture(scope="session")
def media_dir() -> Path:
    if not MEDIA.is_dir():
        pytest.skip(f"real media folder not found at {MEDIA}")
    return MEDIA


@pytest.fixture(scope="session")
def messi_rgb():  # type: ignore[no-untyped-def]
    import cv2

    if not MESSI.is_file():
        pytest.skip("opencv-doc's messi5.jpg is not installed (scripts/install.sh --test)")
    return cv2.cvtColor(cv2.imread(str(MESSI)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
