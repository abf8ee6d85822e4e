"""Who is the patient, and which detected hand is the tested one.

Pure geometry on 2D image keypoints, shared by every backend.

The patient rule (a therapist beside the patient is normal in clinics):
    1. The patient is the first confidently detected person whose shoulder midpoint lies in the
       central 60 % of the image width (the patient sits behind the box, facing the camera).
    2. After that, a detection is the patient only while its shoulder midpoint stays within
       ``max_jump`` shoulder widths of the patient's track (an exponential moving average of
       accepted positions). A jump further than that is another person: the frame is marked
       invalid ("another person in view") and the track is kept, so the detector re-locks.

The hand rule: MediaPipe Hands' left/right label assumes a mirrored selfie image, so it is
ignored. Each detected hand belongs to the nearer of the patient's two pose wrists in the
image; the tested hand is the one assigned to the tested wrist, nearest first, and only if it
is within ``max_hand_gap`` shoulder widths of it (a therapist's hand further away is refused).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX, Hand


@dataclass(frozen=True)
class SelectionParams:
    """Thresholds for the patient and hand rules (distances in shoulder widths).

    ``hand_crop`` is the side of the square searched for the tested hand, centred just past
    the tested wrist.
    """

    min_visibility: float = 0.5
    central_fraction: float = 0.6
    max_jump: float = 1.0
    smoothing: float = 0.2
    max_hand_gap: float = 0.6
    hand_crop: float = 1.4


class PatientTrack:
    """Keeps the patient's identity across frames (rule in the module docstring)."""

    def __init__(self, image_width: int, params: SelectionParams | None = None) -> None:
        self.params = params or SelectionParams()
        self.image_width = image_width
        self.centre: np.ndarray | None = None
        self.width_px: float | None = None

    def accept(self, body_image: np.ndarray, visibility: np.ndarray) -> bool:
        """Whether this detection is the patient; updates the track when it is.

        Args:
            body_image: (8, 2) px, BODY_JOINTS order.
            visibility: (8,) in [0, 1].
        """
        ls, rs = BODY_INDEX["left_shoulder"], BODY_INDEX["right_shoulder"]
        if min(visibility[ls], visibility[rs]) < self.params.min_visibility:
            return self.centre is not None and _near_track(self, body_image)
        centre = 0.5 * (body_image[ls] + body_image[rs])
        width = float(np.linalg.norm(body_image[ls] - body_image[rs]))
        if self.centre is None:
            margin = 0.5 * (1.0 - self.params.central_fraction) * self.image_width
            if not margin <= centre[0] <= self.image_width - margin:
                return False
            self.centre, self.width_px = centre, max(width, 1.0)
            return True
        assert self.width_px is not None
        if np.linalg.norm(centre - self.centre) > self.params.max_jump * self.width_px:
            return False
        a = self.params.smoothing
        self.centre = (1 - a) * self.centre + a * centre
        self.width_px = (1 - a) * self.width_px + a * max(width, 1.0)
        return True


def _near_track(track: PatientTrack, body_image: np.ndarray) -> bool:
    # Shoulders occluded: judge by whichever shoulder is placed at all.
    assert track.centre is not None and track.width_px is not None
    ls, rs = BODY_INDEX["left_shoulder"], BODY_INDEX["right_shoulder"]
    pts = body_image[[ls, rs]]
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return False
    dist = np.linalg.norm(pts.mean(axis=0) - track.centre)
    return bool(dist <= track.params.max_jump * track.width_px)


def pick_tested_hand(
    hand_wrists: np.ndarray,
    body_image: np.ndarray,
    visibility: np.ndarray,
    hand: Hand,
    shoulder_width_px: float,
    params: SelectionParams | None = None,
) -> int | None:
    """Index of the detected hand that is the patient's tested hand, or None.

    Args:
        hand_wrists: (N, 2) px, wrist keypoint of each detected hand.
        body_image: (8, 2) px, the patient's pose.
        visibility: (8,) pose visibilities.
        hand: tested side.
        shoulder_width_px: the patient's shoulder width, sets the distance scale.

    Example:
        >>> body = np.full((8, 2), np.nan); body[4] = (100, 300); body[5] = (400, 300)
        >>> pick_tested_hand(np.array([[395., 310.], [110., 290.]]), body, np.ones(8),
        ...                  "right", 300.0)
        0
    """
    params = params or SelectionParams()
    if len(hand_wrists) == 0:
        return None
    tested = BODY_INDEX[f"{hand}_wrist"]
    other = BODY_INDEX[f"{'left' if hand == 'right' else 'right'}_wrist"]
    if (
        visibility[tested] < params.min_visibility * 0.6
        or not np.isfinite(body_image[tested]).all()
    ):
        return None
    d_tested = np.linalg.norm(hand_wrists - body_image[tested], axis=1)
    if np.isfinite(body_image[other]).all():
        d_other = np.linalg.norm(hand_wrists - body_image[other], axis=1)
    else:
        d_other = np.full(len(hand_wrists), np.inf)
    ok = (d_tested <= d_other) & (d_tested <= params.max_hand_gap * max(shoulder_width_px, 1.0))
    if not ok.any():
        return None
    return int(np.argmin(np.where(ok, d_tested, np.inf)))


def hand_crop_box(
    body_image: np.ndarray,
    visibility: np.ndarray,
    hand: Hand,
    shoulder_width_px: float,
    image_size: tuple[int, int],
    params: SelectionParams | None = None,
) -> tuple[int, int, int, int] | None:
    """The image square in which to look for the tested hand, from a (previous) pose.

    Looking only there means the hand model tracks one hand, the patient's tested one, and
    never a therapist's or the other hand.

    Args:
        body_image: (8, 2) px; visibility: (8,); hand: tested side.
        shoulder_width_px: sets the square's size (``params.hand_crop`` shoulder widths).
        image_size: (width, height) px.

    Returns:
        (x0, y0, x1, y1) px, clipped to the image, or None when the wrist is not seen.
    """
    params = params or SelectionParams()
    wrist = body_image[BODY_INDEX[f"{hand}_wrist"]]
    elbow = body_image[BODY_INDEX[f"{hand}_elbow"]]
    if visibility[BODY_INDEX[f"{hand}_wrist"]] < params.min_visibility * 0.6:
        return None
    if not np.isfinite(wrist).all():
        return None
    # The hand extends beyond the wrist, along the forearm.
    centre = wrist + 0.35 * (wrist - elbow) if np.isfinite(elbow).all() else wrist
    half = max(0.5 * params.hand_crop * shoulder_width_px, 48.0)
    w, h = image_size
    x0, y0 = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
    x1, y1 = int(min(w, centre[0] + half)), int(min(h, centre[1] + half))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return None
    return x0, y0, x1, y1
