"""Optional GPU backends for the calibration stage (SegMAN, SAM 3D Objects).

They load their packages and weights only when built, and raise
``worker.pipeline.errors.BackendUnavailableError`` with what is missing otherwise; the CPU
defaults in ``worker.pipeline.calibration.geometry`` need neither.
"""

from __future__ import annotations


def register_all() -> None:
    """Register the optional backends under their names (building one may still fail)."""
    from worker.pipeline.calibration.backends.sam3d_objects import Sam3dObjectsPointMap
    from worker.pipeline.calibration.backends.segman import SegmanSegmenter
    from worker.pipeline.calibration.masks import register_segmenter
    from worker.pipeline.calibration.normals import register_point_map_source

    register_segmenter("segman", SegmanSegmenter)
    register_point_map_source("sam3d_objects", Sam3dObjectsPointMap)
