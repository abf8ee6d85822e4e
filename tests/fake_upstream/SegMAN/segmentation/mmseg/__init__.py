"""Fake mmseg 0.30 (tests): the same import-time mmcv version assertion."""

import mmcv

__version__ = "0.30.0"
MMCV_MIN = "1.3.13"
MMCV_MAX = "1.8.0"


def digit_version(version_str):
    return tuple(int(x) for x in version_str.split(".")[:3])


mmcv_min_version = digit_version(MMCV_MIN)
mmcv_max_version = digit_version(MMCV_MAX)
mmcv_version = digit_version(mmcv.__version__)

assert mmcv_min_version <= mmcv_version < mmcv_max_version, (
    f"MMCV=={mmcv.__version__} is used but incompatible. "
    f"Please install mmcv>={mmcv_min_version}, <{mmcv_max_version}."
)
