"""Looking for the hand again after an off-forearm refusal (issue 10), at a bounded cost.

Under a bar across the fingers or a block in a fist's grasp the hand model often slides down the
forearm, and ``forearm.off_forearm`` refuses it. Palm detection forced at a low threshold where
the pose puts the hand then often finds the real hand, taken only where it continues the forearm
(``forearm.continues_forearm``) and within reach of the last hand (``forearm.within_reach``).

Each look costs one or two Hands calls (about 23 ms each on 2 cores), so a run of refused frames
gets at most ``SelectionParams.redetect_looks`` looks; the run ends when the tracking itself
finds a hand that is not refused. Why: where the tracking stays locked on a slid fit the looks
would otherwise cost up to two calls a frame for as long as it lasts. On the 24 s 1080p clip
of bench_analyze, looking on every refused frame took 131 looks (224 calls, 5.1 s, 0.16 s per s
of video), nearly all in one run of 131 refused frames; capped at 16 looks a run, 21 calls. On
the tuning occlusion rows (bench_people: thumbs 4.5-7.5 and H3 thumbs, bar and block) the runs
were short or the hand was found early in them: capped at 16, every row came out as without a
cap. The cap was chosen by that cost, 16 leaving room under the bench's budget (35 calls).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX, Hand
from worker.pipeline.pose.forearm import continues_forearm, within_reach
from worker.pipeline.pose.selection import SelectionParams, reacquire_box, square_around

# Palm detection's threshold when looking again after an off-forearm refusal.
REDETECT_CONFIDENCE = 0.2

Found = tuple[np.ndarray, np.ndarray, float]  # image (21, 2) px, hand-local (21, 3) m, score


def hands_found(result: Any, x0: int, y0: int, cw: int, ch: int) -> list[Found]:
    """Each hand of a MediaPipe Hands ``result`` on the crop at (x0, y0) px, (cw, ch) px in size:
    (image (21, 2) px in the whole frame, hand-local world (21, 3) m, handedness score)."""
    out: list[Found] = []
    for i, d in enumerate(result.multi_hand_landmarks or []):
        image = np.array([(x0 + p.x * cw, y0 + p.y * ch) for p in d.landmark])
        world = result.multi_hand_world_landmarks[i].landmark
        score = float(result.multi_handedness[i].classification[0].score)
        out.append((image, np.array([(p.x, p.y, p.z) for p in world]), score))
    return out


class Redetector:
    """The re-detection's state for one clip: the Hands model, the hand's recent palm length,
    the last hand measured, and the looks spent on the current run of refused frames.

    Args:
        hands: a MediaPipe Hands in static mode at ``REDETECT_CONFIDENCE`` (``process(rgb)``).
        params: ``redetect_looks`` (looks per run of refused frames; 0 = no cap) and the
            thresholds of ``continues_forearm`` and ``within_reach``.
    """

    def __init__(self, hands: Any, params: SelectionParams) -> None:
        self._hands = hands
        self._params = params
        self.calls = 0  # Hands calls made (for the benches)
        self.reset()

    def reset(self) -> None:
        self.palm_px: float | None = None
        self._last: tuple[np.ndarray, int] | None = None  # last hand measured, frames since
        self._looks = 0  # in this run of refused frames

    def close(self) -> None:
        if self._hands is not None:
            self._hands.close()
        self._hands = None

    def measured(self, image: np.ndarray | None, redetected: bool = False) -> None:
        """After each frame: the hand measured on it (image (21, 2) px), or None. A hand the
        tracking found (not ``redetected``) ends the run of refused frames and keeps the palm
        length (a slow average, its image length changing with its turn)."""
        if self._last is not None:
            self._last = (self._last[0], self._last[1] + 1)
        if image is None:
            return
        self._last = (image[0], 0)
        if redetected:
            return
        self._looks = 0
        palm = float(np.linalg.norm(image[9] - image[0]))
        if np.isfinite(palm) and palm > 0:
            self.palm_px = palm if self.palm_px is None else 0.8 * self.palm_px + 0.2 * palm

    def look(
        self, rgb: np.ndarray, knuckles: np.ndarray, body_image: np.ndarray, hand: Hand,
        width_px: float,
    ) -> Found | None:  # fmt: skip
        """After an ``off_forearm`` refusal: palm detection on the pose's hand region
        (``reacquire_box``), then on a square further on along the forearm (where a pose wrist
        lagging on a covered fist leaves the hand), unless this run's looks are spent; a hand
        found there taken only if it ``continues_forearm`` and is ``within_reach``.

        Args:
            rgb: (H, W, 3) uint8; knuckles: (3, 2) px, the pose's pinky/index/thumb points;
            body_image: (8, 2) px; width_px: shoulder width, px.
        """
        cap = self._params.redetect_looks
        if self._hands is None or (cap and self._looks >= cap):
            return None
        h, w = rgb.shape[:2]
        wrist = body_image[BODY_INDEX[f"{hand}_wrist"]]
        forearm = wrist - body_image[BODY_INDEX[f"{hand}_elbow"]]
        if not np.isfinite(forearm).all():
            return None
        self._looks += 1
        tight = reacquire_box(wrist, wrist - forearm, knuckles, (w, h))
        ahead = square_around(wrist + 0.5 * forearm, 1.2 * float(np.linalg.norm(forearm)), (w, h))
        for box in (tight, ahead):
            found = None if box is None else self._look_in(rgb, box, body_image, hand, width_px)
            if found is not None:
                return found
        return None

    def _look_in(
        self, rgb: np.ndarray, box: tuple[int, int, int, int], body_image: np.ndarray,
        hand: Hand, width_px: float,
    ) -> Found | None:  # fmt: skip
        """The hand nearest the pose wrist among those found in ``box`` (x0, y0, x1, y1) px
        that continue the forearm within reach of the last hand, or None."""
        x0, y0, x1, y1 = box
        assert self._hands is not None
        self.calls += 1
        result = self._hands.process(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
        wrist = body_image[BODY_INDEX[f"{hand}_wrist"]]
        last, since = self._last or (None, 0)
        kept = [f for f in hands_found(result, x0, y0, x1 - x0, y1 - y0)
                if not continues_forearm(f[0], body_image, hand, self.palm_px, self._params)
                and not within_reach(f[0][0], last, since + 1, width_px, self._params)]  # fmt: skip
        return min(kept, key=lambda f: float(np.linalg.norm(f[0][0] - wrist)), default=None)
