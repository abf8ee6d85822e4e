"""Synthetic Box and Block Test recordings, for tests, benchmarks and the demo. SYNTHETIC DATA.

A seated subject faces the camera and repeats a reach–grasp–transport–release cycle. Joint
angles (trunk lean, shoulder elevation and plane, elbow, wrist, 14 finger flexions) are drawn as
smooth keyframed curves with per-subject variation (body size, posture offsets, grip style,
tempo) and per-cycle jitter (``movement``); impaired variants edit that movement
(``conditions``); 3D body and hand keypoints follow by forward kinematics (``skeleton``), get
pose-estimator-like noise and tracking dropouts, are seen by a camera pitched down by a random
angle, and then go through the SAME code as real pose output (``kinematics.compute_angles``;
``recording``) and the same writers as ``bbt analyze`` (``writer``). Each recording keeps the
truth its generator used (``SyntheticRecording.truth``, summary.json ``truth``: transports and
every attempt's phase boundaries) for checking ``worker.pipeline.movement``.
"""

from worker.pipeline.synth.conditions import CONDITIONS, HEALTHY, Condition
from worker.pipeline.synth.movement import CHANNEL, CHANNELS, FPS, Subject, make_subject
from worker.pipeline.synth.recording import SyntheticRecording, synthetic_recording
from worker.pipeline.synth.writer import (
    MANIFEST,
    MANIFEST_COLUMNS,
    write_recording,
    write_synthetic_set,
)

__all__ = [
    "CHANNEL",
    "CHANNELS",
    "CONDITIONS",
    "FPS",
    "HEALTHY",
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "Condition",
    "Subject",
    "SyntheticRecording",
    "make_subject",
    "synthetic_recording",
    "write_recording",
    "write_synthetic_set",
]
