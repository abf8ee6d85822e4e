"""Typed pipeline errors, each carrying a plain-language reason a therapist can act on."""

from __future__ import annotations


class PipelineError(Exception):
    """Base of every error the pipeline raises on bad input.

    ``reason`` is one sentence for the user: what is wrong and what to do. ``code`` is a stable
    machine-readable name (stored with a failed job, used by tests).
    """

    code = "pipeline_error"

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class VideoError(PipelineError):
    code = "video_error"


class NotAVideoError(VideoError):
    code = "not_a_video"


class UndecodableVideoError(VideoError):
    code = "undecodable"


class NoFramesError(VideoError):
    code = "no_frames"


class VideoTooShortError(VideoError):
    code = "too_short"


class VideoTooLongError(VideoError):
    code = "too_long"


class UnsupportedResolutionError(VideoError):
    code = "unsupported_resolution"


class PoseError(PipelineError):
    code = "pose_error"


class BackendUnavailableError(PoseError):
    """A model backend cannot run here: its package, weights or GPU is missing."""

    code = "backend_unavailable"


class NoPersonError(PoseError):
    code = "no_person"


class CalibrationError(PipelineError):
    code = "calibration_error"


class ReferenceSetError(PipelineError):
    """A healthy reference cannot be built, read or used."""

    code = "reference_error"


class ReferenceBuildError(ReferenceSetError):
    code = "reference_build"


class InvalidReferenceError(ReferenceSetError):
    """The file is not a reference, or its content does not match its hash."""

    code = "invalid_reference"
