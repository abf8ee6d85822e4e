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
from worker.pipeline.pose.base import BODY_INDEX, J_BODY, J_HAND, Hand, PoseFrame, register
from worker.pipeline.pose.forearm import ARM_FROM_HAND, REDETECTED, arm_seen_by_hand, off_forearm
from worker.pipeline.pose.redetect import REDETECT_CONFIDENCE, Redetector, hands_found
from worker.pipeline.pose.selection import (
    PatientTrack,
    SelectionParams,
    hand_crop_box,
    pick_tested_hand,
    reacquire_box,
    square_around,
)

log = logging.getLogger(__name__)

# MediaPipe Pose landmark numbers of BODY_JOINTS, and of each hand's pinky/index/thumb points.
_MP_BODY = (11, 12, 13, 14, 15, 16, 23, 24)
_MP_KNUCKLES = {"left": (17, 19, 21), "right": (18, 20, 22)}
# After this many frames without the hand, its search square grows (``widen_lost``).
# A frame whose hand was kept by its track while the pose's wrist went elsewhere (onto a
# neighbour's hand): the hand is measured, the arm is not (the wrist's visibility is zeroed).
HELD = "pose wrist off the tracked hand (on another hand?); arm not measured"
_LOST_FRAMES = 3


class MediaPipePoseEstimator:
    """MediaPipe Pose + Hands with the patient/hand rules of ``selection``.

    Args:
        crop_hand: look for the tested hand only in a square around the tested wrist of the
            previous frame's pose (``selection.hand_crop_box``), tracking up to two hands there
            (the patient's and a therapist's touching it); the one continuing the patient's
            forearm is taken. When off, the whole frame is searched.
        reacquire: when no acceptable hand was found, look again at once in a tight square
            derived from this frame's wrist, elbow and the pose's knuckle points, with palm
            detection forced (as Holistic derives its hand region from the pose); the search
            square also grows ``widen_lost`` times while the hand stays lost. And when the
            hand found is refused as slid down the forearm (``off_forearm``), look again there
            and further on along the forearm, taking a hand only where it continues the
            forearm (``continues_forearm``), at most ``selection.redetect_looks`` times in a
            run of refused frames (``redetect``; ``selection.redetect`` turns this off).
        follow_hand: centre the next frame's search square on the hand found (a pose wrist
            stuck on a brace lags behind the hand); else on the pose wrist.
        max_num_hands: hands tracked at once (in the square or on the whole frame).
        min_detection_confidence, min_tracking_confidence: MediaPipe's thresholds.
        selection: patient and hand-assignment thresholds.
        concurrent: run Hands in a second thread while Pose runs (MediaPipe releases the GIL,
            so this uses two cores); results are identical to running them one after another.
    """

    name = "mediapipe"

    def __init__(
        self,
        crop_hand: bool = True,
        reacquire: bool = True,
        widen_lost: float = 1.6,
        follow_hand: bool = True,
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
        self._reacquire = reacquire
        self._widen_lost = widen_lost
        self._follow_hand = follow_hand
        self._max_num_hands = max_num_hands
        self._crop: tuple[int, int, int, int] | None = None
        self._lost = 0
        self._prev_hand: np.ndarray | None = None
        self._held = 0
        self._still_hands = None
        self._selection = selection or SelectionParams()
        self._pose = None
        self._hands = None
        self._redetect: Redetector | None = None
        self._redetect_calls = 0  # of closed re-detectors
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
        if self._reacquire:
            self._still_hands = solutions.hands.Hands(
                static_image_mode=True, model_complexity=1, max_num_hands=2, **self._options
            )
        if self._reacquire and self._selection.redetect:
            # Low confidence: under a bar or a block the palm scores low, and what is found is
            # kept only where it continues the forearm (``continues_forearm``).
            self._redetect = Redetector(solutions.hands.Hands(
                static_image_mode=True, model_complexity=1, max_num_hands=2,
                min_detection_confidence=REDETECT_CONFIDENCE,
            ), self._selection)  # fmt: skip
        self._track = None
        self._crop = None
        self._lost = 0
        self._prev_hand = None
        self._held = 0

    def close(self) -> None:
        self._redetect_calls = self.redetect_calls()
        for model in (self._pose, self._hands, self._still_hands, self._redetect):
            if model is not None:
                model.close()
        self._pose = self._hands = self._still_hands = self._redetect = None

    def redetect_calls(self) -> int:
        """Hands calls the re-detection after an off-forearm refusal made so far (benches)."""
        return self._redetect_calls + (self._redetect.calls if self._redetect else 0)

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
        width_px = self._track.width_px or 1.0
        found = self._tested_hand(hands, (x0, y0, x1 - x0, y1 - y0), body_image, vis, hand)
        if found is None and self._reacquire:
            found = self._reacquire_hand(rgb, lm, body_image, vis, hand)
        self._lost = 0 if found is not None else self._lost + 1
        by_track = found is not None and self._by_track_only(found[0], body_image, vis, hand)
        self._remember(found, body_image, hand, width_px)
        if self._crop_hand and found is not None and self._follow_hand:
            # Follow the hand itself while it is found (a pose wrist can lag behind it).
            self._crop = square_around(found[0].mean(axis=0), self._selection.hand_crop * width_px,
                                       (w, h))  # fmt: skip
        elif self._crop_hand:
            widen = self._widen_lost if self._lost >= _LOST_FRAMES else 1.0
            self._crop = hand_crop_box(
                body_image, vis, hand, width_px, (w, h), self._selection, widen
            )
        # Judged after the search state is kept: refusing a real hand here must not derail the
        # track (on the composite of test_people_real a refused real hand, 0.25 forearm lengths
        # behind a lagging pose wrist, sent the search onto the other person's hand).
        off = "" if found is None or by_track else off_forearm(found[0][0], body_image, hand,
                                                                self._selection)  # fmt: skip
        redetected = None
        if off and self._redetect is not None:
            knuckles = _knuckles(lm, hand, w, h)
            redetected = self._redetect.look(rgb, knuckles, body_image, hand, width_px)
            if redetected is not None:
                found, off = redetected, ""
        if self._redetect is not None:
            kept = found is not None and not off
            self._redetect.measured(found[0] if kept else None, redetected is not None)
        if found is None or off:
            note = off or ("no hand detected" if not hands.multi_hand_landmarks else
                           f"{hand} hand not found near the {hand} wrist")  # fmt: skip
            empty = PoseFrame.empty(note)
            return PoseFrame(body_world, body_image, vis, empty.hand_world, empty.hand_image,
                             0.0, note)  # fmt: skip
        hand_image, local, score = found
        # One frame of reference: the hand's wrist onto the body's wrist.
        wrist = body_world[4 if hand == "left" else 5]
        hand_world = local - local[0] + wrist
        assert body_world.shape == (J_BODY, 3) and hand_world.shape == (J_HAND, 3)
        if by_track:
            # The hand is hers, but the pose's arm ends on another hand: no arm angle holds.
            vis = vis.copy()
            vis[BODY_INDEX[f"{hand}_wrist"]] = 0.0
            return PoseFrame(body_world, body_image, vis, hand_world, hand_image, score, HELD)
        seen = arm_seen_by_hand(vis, body_image, hand_image, score, hand, width_px,
                                self._selection)  # fmt: skip
        note = ARM_FROM_HAND if (seen != vis).any() else ""
        if redetected is not None:
            note = f"{REDETECTED}; {note}" if note else REDETECTED
        return PoseFrame(body_world, body_image, seen, hand_world, hand_image, score, note)

    def _by_track_only(
        self, image: np.ndarray, body_image: np.ndarray, vis: np.ndarray, hand: Hand
    ) -> bool:
        """Whether the hand found (image (21, 2) px) was taken only for continuing the hand
        track: the pose rules alone (no ``previous``) would refuse it."""
        if self._prev_hand is None or self._held >= self._selection.hold_frames:
            return False
        assert self._track is not None
        return pick_tested_hand(
            image[[0]], body_image, vis, hand, self._track.width_px or 1.0, self._selection,
            hand_mcps=image[[9]],
        ) is None  # fmt: skip

    def _remember(
        self,
        found: tuple[np.ndarray, ...] | None,
        body_image: np.ndarray,
        hand: Hand,
        width_px: float,
    ) -> None:
        """Keep the hand's wrist for the next frame's continuity (``pick_tested_hand``'s
        ``previous``), counting the frames it was held away from the pose wrist."""
        if found is None:
            self._prev_hand, self._held = None, 0
            return
        self._prev_hand = found[0][0]
        gap = np.linalg.norm(found[0][0] - body_image[BODY_INDEX[f"{hand}_wrist"]])
        away = not gap <= self._selection.max_hand_gap * width_px
        self._held = self._held + 1 if away else 0

    def _tested_hand(
        self,
        hands: Any,
        crop: tuple[int, int, int, int],
        body_image: np.ndarray,
        vis: np.ndarray,
        hand: Hand,
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The tested hand among a Hands result on ``crop`` (x0, y0, width, height) px:
        (image (21, 2) px, hand-local world (21, 3) m, score), or None."""
        found = hands_found(hands, *crop)
        if not found:
            return None
        assert self._track is not None
        idx = pick_tested_hand(
            np.array([f[0][0] for f in found]), body_image, vis, hand,
            self._track.width_px or 1.0, self._selection,
            hand_mcps=np.array([f[0][9] for f in found]),
            previous=self._prev_hand if self._held < self._selection.hold_frames else None,
        )  # fmt: skip
        return None if idx is None else found[idx]

    def _reacquire_hand(
        self, rgb: np.ndarray, lm: Any, body_image: np.ndarray, vis: np.ndarray, hand: Hand
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Palm detection forced on a tight square from this frame's pose (see ``reacquire``)."""
        h, w = rgb.shape[:2]
        if vis[BODY_INDEX[f"{hand}_wrist"]] < self._selection.min_visibility * 0.6:
            return None
        knuckles = _knuckles(lm, hand, w, h)
        box = reacquire_box(
            body_image[BODY_INDEX[f"{hand}_wrist"]], body_image[BODY_INDEX[f"{hand}_elbow"]],
            knuckles, (w, h),
        )  # fmt: skip
        if box is None or self._still_hands is None:
            return None
        x0, y0, x1, y1 = box
        result = self._still_hands.process(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
        return self._tested_hand(result, (x0, y0, x1 - x0, y1 - y0), body_image, vis, hand)


def _knuckles(lm: Any, hand: Hand, w: int, h: int) -> np.ndarray:
    """(3, 2) px: the pose's pinky, index and thumb points of ``hand`` (MediaPipe landmarks)."""
    return np.array([(lm[i].x * w, lm[i].y * h) for i in _MP_KNUCKLES[hand]])


@register("mediapipe")
def _factory(**options: object) -> MediaPipePoseEstimator:
    return MediaPipePoseEstimator(**options)  # type: ignore[arg-type]
