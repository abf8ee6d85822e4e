"""Stage 3, pose: the types every pose backend returns, and the backend Protocol + registry.

Coordinates (camera-aligned, OpenCV axes): x right, y down, z forward (away from the camera),
metres. Body joints are relative to the body's own origin (MediaPipe: mid-hip); the tested
hand's 21 joints are translated so that its wrist sits on the body's wrist, so every 3D point of
a frame lives in one frame of reference. Untracked joints are NaN, never invented.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.registry import Registry

Hand = Literal["left", "right"]

BODY_JOINTS: tuple[str, ...] = (
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
)
J_BODY = len(BODY_JOINTS)
BODY_INDEX = {name: i for i, name in enumerate(BODY_JOINTS)}

# The 21-point hand in MediaPipe order: wrist, then thumb CMC..TIP, index MCP..TIP, middle,
# ring, little.
HAND_JOINTS: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)  # fmt: skip
J_HAND = len(HAND_JOINTS)


@dataclass(frozen=True)
class PoseFrame:
    """One frame's pose of the patient.

    Attributes:
        body_world: (8, 3) metres, camera-aligned, BODY_JOINTS order; NaN where untracked.
        body_image: (8, 2) pixels (x, y) in the upright frame; NaN where untracked.
        body_visibility: (8,) in [0, 1]; 0 where untracked.
        hand_world: (21, 3) metres, the tested hand, wrist on body_world's wrist; NaN if absent.
        hand_image: (21, 2) pixels; NaN if absent.
        hand_score: detection confidence of the tested hand in [0, 1]; 0 if absent.
        note: why something is missing ("" when the frame is complete).
    """

    body_world: np.ndarray
    body_image: np.ndarray
    body_visibility: np.ndarray
    hand_world: np.ndarray
    hand_image: np.ndarray
    hand_score: float
    note: str = ""

    @staticmethod
    def empty(note: str) -> PoseFrame:
        return PoseFrame(
            body_world=np.full((J_BODY, 3), np.nan),
            body_image=np.full((J_BODY, 2), np.nan),
            body_visibility=np.zeros(J_BODY),
            hand_world=np.full((J_HAND, 3), np.nan),
            hand_image=np.full((J_HAND, 2), np.nan),
            hand_score=0.0,
            note=note,
        )


@dataclass(frozen=True)
class PoseSequence:
    """A recording's poses, stacked.

    Attributes:
        times_s: (T,) seconds.
        body_world: (T, 8, 3) metres; body_image: (T, 8, 2) px; body_visibility: (T, 8).
        hand_world: (T, 21, 3) metres; hand_image: (T, 21, 2) px; hand_score: (T,).
        notes: per-frame reason strings ("" = complete).
        hand: the tested hand.
        backend: name and version of the estimator that produced it.
        image_size: (width, height) px of the frames it saw.
    """

    times_s: np.ndarray
    body_world: np.ndarray
    body_image: np.ndarray
    body_visibility: np.ndarray
    hand_world: np.ndarray
    hand_image: np.ndarray
    hand_score: np.ndarray
    notes: tuple[str, ...]
    hand: Hand
    backend: str
    image_size: tuple[int, int]
    meta: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = self.times_s.shape[0]
        for name, shape in (
            ("body_world", (T, J_BODY, 3)),
            ("body_image", (T, J_BODY, 2)),
            ("body_visibility", (T, J_BODY)),
            ("hand_world", (T, J_HAND, 3)),
            ("hand_image", (T, J_HAND, 2)),
            ("hand_score", (T,)),
        ):
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"PoseSequence.{name} has shape {got}, expected {shape}")
        if len(self.notes) != T:
            raise ValueError("PoseSequence.notes must have one entry per frame")

    def __len__(self) -> int:
        return int(self.times_s.shape[0])

    @staticmethod
    def stack(
        frames: Iterable[tuple[float, PoseFrame]],
        hand: Hand,
        backend: str,
        image_size: tuple[int, int],
    ) -> PoseSequence:
        items = list(frames)

        def arr(attr: str, shape: tuple[int, ...]) -> np.ndarray:
            if not items:
                return np.zeros((0, *shape))
            return np.stack([np.asarray(getattr(f, attr), dtype=float) for _, f in items])

        return PoseSequence(
            times_s=np.array([t for t, _ in items], dtype=float),
            body_world=arr("body_world", (J_BODY, 3)),
            body_image=arr("body_image", (J_BODY, 2)),
            body_visibility=arr("body_visibility", (J_BODY,)),
            hand_world=arr("hand_world", (J_HAND, 3)),
            hand_image=arr("hand_image", (J_HAND, 2)),
            hand_score=np.array([f.hand_score for _, f in items], dtype=float),
            notes=tuple(f.note for _, f in items),
            hand=hand,
            backend=backend,
            image_size=image_size,
        )


class PoseEstimator(Protocol):
    """A per-frame 3D body + hand estimator.

    Created once per process (model loading is slow); ``estimate`` is called frame after frame
    in time order, so a backend may track between calls. ``reset`` starts a new clip.
    """

    name: str
    version: str

    def estimate(self, rgb: np.ndarray, hand: Hand) -> PoseFrame:
        """Args: rgb (H, W, 3) uint8 upright frame; hand: the tested hand."""
        ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


PoseFactory = Callable[..., PoseEstimator]


def _load_builtin_backends() -> None:
    # Importing the modules registers them; the heavy libraries inside load lazily.
    from worker.pipeline.pose import mediapipe_backend, sam3d_body  # noqa: F401


BACKENDS: Registry[PoseEstimator] = Registry(
    "pose backend", BackendUnavailableError, _load_builtin_backends
)
available_backends = BACKENDS.names
create_estimator = BACKENDS.create
_QUEUES: dict[str, str] = {}


def register(name: str, *, queue: str = "default") -> Callable[[PoseFactory], PoseFactory]:
    """Decorator: make a backend constructible by name (``create_estimator(name)``).

    ``queue`` is the worker queue its jobs go to: "default" (CPU workers) or "gpu".
    """

    def deco(factory: PoseFactory) -> PoseFactory:
        _QUEUES[name] = queue
        return BACKENDS.register(name, factory)

    return deco


def backend_queue(name: str) -> str:
    """The queue a backend declared (without creating it, so no model is loaded)."""
    BACKENDS.names()  # registers the built-in backends
    return _QUEUES.get(name, "default")
