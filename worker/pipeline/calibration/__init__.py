"""Stage 2, calibration: camera pitch and roll from the BBT box (DESIGN §3.2, paper §2.2).

Axes are those of ``worker.pipeline.camera``: OpenCV camera axes (x right, y down, z forward),
world y down along gravity, ``world = camera_to_world(pitch, roll) @ camera``; pitch is the
optical axis's tilt below the horizontal (positive = looking down), roll the rotation about the
optical axis (positive = camera turned clockwise seen from behind). Frame indices are on the
pipeline's resampled timeline (``video.TIMELINE_FPS``).

The paper's algorithm, one module per step (the ``auto`` method):

1. ``masks``: a ``BoxSegmenter`` masks the box in sampled frames (``frames``); the masks are
   filtered, voted and the best frame t* chosen. The CPU default is the wood-colour prior
   (``wood``); SegMAN plugs in as ``segman`` (``backends``).
2. ``pointmap``: a ``PointMapSource`` gives the point map of t*. The CPU default fits the known
   box (``box``) to the voted mask (``boxfit``), refines the fit on the image's edges (the
   kept frames' median, ``frames.still_image``; ``boxedges``) and ray-casts it; SAM 3D
   Objects plugs in as ``sam3d_objects`` (``backends``).
3. ``normals``: the pitch is 90° − the median of θ = atan2(n_z, −n_y) over the front face.

The other methods: ``marker`` (a printed ArUco marker), ``corners`` (four clicked top-rim
corners, refused unless they form a plausible rim), ``setup`` (a saved camera setup,
``setups``) and ``device`` (the phone's gravity recorded by the capture page, ``device``).
``methods`` holds the name -> method registry and the entry points; ``automatic`` the policy for
recordings nobody calibrated by hand (which methods, and when a result is ``trusted``).
``scenes`` (with ``scene_extras``) renders synthetic scenes with a known answer for tests and
benches.

Every result is a ``camera.Calibration`` with ``trusted`` (only a trusted one is applied to the
angles: ``camera.applies`` / ``camera.withheld``) and ``details`` (JSON-serialisable) carrying a
plain-language ``reason``, the best frame, the box outline and the horizon line in image pixels
(``overlay``), for the overlay on the recording page.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from worker.pipeline.calibration.automatic import AUTOMATIC_METHODS, calibrate_automatically
    from worker.pipeline.calibration.frames import (
        IMAGE_SUFFIXES,
        SamplingParams,
        read_frame,
        read_image,
        sample_indices,
    )
    from worker.pipeline.calibration.methods import (
        CalibrationParams,
        calibrate_frames,
        calibrate_video,
    )

# The public names load their module on first use (PEP 562), so importing one light module of
# the package (``setups``, ``camera`` users) does not pull in PyAV and OpenCV; the web process
# stays small.
_MODULE_OF = {
    "AUTOMATIC_METHODS": "automatic",
    "calibrate_automatically": "automatic",
    "IMAGE_SUFFIXES": "frames",
    "SamplingParams": "frames",
    "read_frame": "frames",
    "read_image": "frames",
    "sample_indices": "frames",
    "CalibrationParams": "methods",
    "calibrate_frames": "methods",
    "calibrate_video": "methods",
}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{module}"), name)


__all__ = [
    "AUTOMATIC_METHODS",
    "IMAGE_SUFFIXES",
    "CalibrationParams",
    "SamplingParams",
    "calibrate_automatically",
    "calibrate_frames",
    "calibrate_video",
    "read_frame",
    "read_image",
    "sample_indices",
]
