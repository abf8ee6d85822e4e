"""Fake mmcv (tests): only a version, chosen by FAKE_MMCV_VERSION."""

import os

__version__ = os.environ.get("FAKE_MMCV_VERSION", "1.7.2")
