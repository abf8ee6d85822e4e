"""Default pose backend: MediaPipe legacy Pose + Hands on the CPU (models ship in the wheel).

Pose gives ``pose_world_landmarks`` (metres, hip-centred, camera-aligned axes) and Hands gives
``multi_hand_world_landmarks`` (metres, hand-centred, camera-aligned). Both run in tracking mode
(``static_image_mode=False``) with model_complexity 1: other complexities try to download a model.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.pose.base import J_BODY, J_HAND, Hand, PoseFrame, register
from worker.pipeline.pose.selection import (
    PatientTrack,
    SelectionParams,
    hand_crop_box,
    pick_tested_hand,
)

log = logging.getLogger(__name__)

# MediaPipe Pose landmark numbers of BODY_JOINTS.
_MP_BODY = (11, 12, 13, 14, 15, 16, 23, 24)


class MediaPipePoseEstimator:
    """MediaPipe Pose + Hands with the patient/hand rules of ``selection``.

    Args:
        crop_hand: look for the tested hand only in a square around the tested wrist of the
            previous frame's pose (``selection.hand_crop_box``), tracking one hand. Palm
            detection, the costly part, then runs only when that hand is lost, and another
            person's hand cannot be picked up. When off, the whole frame is searched.
        max_num_hands: hands tracked at once on the whole frame (when not cropping).
        min_detection_confidence, min_tracking_confidence: MediaPipe's thresholds.
        selection: patient and hand-assignment thresholds.
        concurrent: run Hands in a second thread while Pose runs (MediaPipe releases the GIL,
            so this uses two cores); results are identical to running them one after another.
    """

    name = "mediapipe"

    def __init__(
        self,
        crop_hand: bool = True,
        max_num_hands: int = 2,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        selection: SelectionParams | None = None,
        concurrent: bool = True,
    ) -> None:
        try:
            import mediapipe as mp
        except ImportError as exc:  # pragma: no cover - install problem
            raise BackendUnavailableError(
                "MediaPipe is not installed; run scripts/install.sh (it pins mediapipe==0.10.21)."
            ) from exc
        self.version = f"mediapipe {mp.__version__}"
        self._mp = mp
        self._options = dict(
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self._crop_hand = crop_hand
        self._max_num_hands = 1 if crop_hand else max_num_hands
        self._crop: tuple[int, int, int, int] | None = None
        self._selection = selection or SelectionParams()
        self._pose = None
        self._hands = None
        self._track: PatientTrack | None = None
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="hands") if concurrent else None
        self.reset()

    def reset(self) -> None:
        self.close()
        solutions = self._mp.solutions
        self._pose = solutions.pose.Pose(
            static_image_mode=False, model_complexity=1, smooth_landmarks=True, **self._options
        )
        self._hands = solutions.hands.Hands(
            static_image_mode=False,
            model_complexity=1,
            max_num_hands=self._max_num_hands,
            **self._options,
        )
        self._track = None
        self._crop = None

    def close(self) -> None:
        for model in (self._pose, self._hands):
            if model is not None:
                model.close()
        self._pose = self._hands = None

    def __del__(self) -> None:
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=False)  # type: ignore[union-attr]

    def estimate(self, rgb: np.ndarray, hand: Hand) -> PoseFrame:
        """Args: rgb (H, W, 3) uint8, upright; hand: the tested side."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
        assert self._pose is not None and self._hands is not None
        h, w = rgb.shape[:2]
        if self._track is None:
            self._track = PatientTrack(w, self._selection)
        rgb.flags.writeable = False  # lets MediaPipe skip a copy
        # Hands needs only the previous frame's pose (for its crop), so it runs concurrently
        # with this frame's Pose; both still see every frame in order.
        crop = self._crop
        x0, y0, x1, y1 = crop or (0, 0, w, h)
        hand_rgb = np.ascontiguousarray(rgb[y0:y1, x0:x1]) if crop else rgb
        hands_job = self._pool.submit(self._hands.process, hand_rgb) if self._pool else None
        pose = self._pose.process(rgb)
        hands = hands_job.result() if hands_job else self._hands.process(hand_rgb)
        self._crop = None
        if pose.pose_landmarks is None or pose.pose_world_landmarks is None:
            return PoseFrame.empty("no person detected")
        lm = pose.pose_landmarks.landmark
        wl = pose.pose_world_landmarks.landmark
        body_image = np.array([(lm[i].x * w, lm[i].y * h) for i in _MP_BODY])
        body_world = np.array([(wl[i].x, wl[i].y, wl[i].z) for i in _MP_BODY])
        vis = np.array([lm[i].visibility for i in _MP_BODY])
        if not self._track.accept(body_image, vis):
            return PoseFrame.empty("another person in view (not the patient)")
        if self._crop_hand:
            width_px = self._track.width_px or 1.0
            self._crop = hand_crop_box(body_image, vis, hand, width_px, (w, h), self._selection)

        hand_world = np.full((J_HAND, 3), np.nan)
        hand_image = np.full((J_HAND, 2), np.nan)
        score, note = 0.0, ""
        detected = hands.multi_hand_landmarks or []
        cw, ch = x1 - x0, y1 - y0

        def px(p: Any) -> tuple[float, float]:  # crop-normalised -> frame pixels
            return (x0 + p.x * cw, y0 + p.y * ch)

        if detected:
            wrists = np.array([px(d.landmark[0]) for d in detected])
            idx = pick_tested_hand(
                wrists, body_image, vis, hand, self._track.width_px or 1.0, self._selection
            )
            if idx is None:
                note = f"{hand} hand not found near the {hand} wrist"
            else:
                d = detected[idx]
                hand_image = np.array([px(p) for p in d.landmark])
                hw = hands.multi_hand_world_landmarks[idx].landmark
                local = np.array([(p.x, p.y, p.z) for p in hw])
                # One frame of reference: the hand's wrist onto the body's wrist.
                wrist = body_world[4 if hand == "left" else 5]
                hand_world = local - local[0] + wrist
                score = float(hands.multi_handedness[idx].classification[0].score)
        else:
            note = "no hand detected"
        assert body_world.shape == (J_BODY, 3)
        return PoseFrame(body_world, body_image, vis, hand_world, hand_image, score, note)


@register("mediapipe")
def _factory(**options: object) -> MediaPipePoseEstimator:
    return MediaPipePoseEstimator(**options)  # type: ignore[arg-type]
