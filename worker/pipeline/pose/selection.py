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
image, and only if it is within ``max_hand_gap`` shoulder widths of it (a therapist's hand
further away is refused). Among those, the tested hand is the one that continues the patient's
forearm: its wrist near the pose wrist and its palm (wrist -> middle MCP) pointing on from the
elbow -> wrist direction. A therapist's hand gripping the patient's wrist lies on the wrist too,
but points along the therapist's own forearm, so nearness alone would pick it (issue 10).
Once tracked, the hand keeps to the hand it followed (a hand moves less than ``max_step``
shoulder widths a frame; the pose wrist can jump onto a neighbour's hand), for at most
``hold_frames`` frames away from the pose wrist. A hand found whose wrist lies well behind the
pose wrist (toward the elbow) is a hand model slid down the forearm and is refused with the reason
(``forearm.off_forearm``), then looked for again where the pose puts it (what is found there
guarded by ``forearm.continues_forearm``); a hand found on the forearm vouches for a wrist and
elbow the pose half sees (``forearm.arm_seen_by_hand``).

Following the chosen patient (``PatientView``): the models see a crop centred on the patient's
seat, with every other person's head greyed out (MediaPipe's person detector keys on heads), and
each frame's skeleton must stay on the patient's track (``PatientView.check``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX, Hand, PoseSequence


@dataclass(frozen=True)
class SelectionParams:
    """Thresholds for the patient and hand rules (distances in shoulder widths).

    ``hand_crop`` is the side of the square searched for the tested hand, centred just past
    the tested wrist. ``max_step`` (per frame) and ``hold_frames`` keep the hand track on the
    hand it followed when the pose wrist leaves it (``pick_tested_hand``): 0.45 shoulder widths
    a frame is about 2.4 m/s at 15 fps, faster than a hand moves in the test, and 10 frames
    (0.3-0.7 s) outlast the pose wrist's stay on the neighbour's hand in composite B (0.4 s).
    Chosen on the tuned composites A and B with the second person 5-12 frames ahead.
    ``max_behind`` (forearm lengths, not shoulder widths): see ``forearm.off_forearm``;
    ``arm_from_hand``: see ``forearm.arm_seen_by_hand``; ``redetect*`` (forearm lengths; the
    palm as a ratio): see ``forearm.continues_forearm``; ``redetect_looks``: see
    ``redetect.Redetector``.
    """

    min_visibility: float = 0.5
    central_fraction: float = 0.6
    max_jump: float = 1.0
    smoothing: float = 0.2
    max_hand_gap: float = 0.6
    hand_crop: float = 1.4
    forearm_weight: float = 0.5
    min_forearm_cos: float = -0.5
    along_reach: float = 1.2
    along_width: float = 0.35
    along_cos: float = 0.7
    max_step: float = 0.45
    hold_frames: int = 10
    max_behind: float = 0.2
    arm_from_hand: bool = True
    redetect: bool = True
    redetect_ahead: float = 0.8
    redetect_across: float = 0.15
    redetect_palm: tuple[float, float] = (0.25, 1.5)
    redetect_looks: int = 16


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
    hand_mcps: np.ndarray | None = None,
    previous: np.ndarray | None = None,
) -> int | None:
    """Index of the detected hand that is the patient's tested hand, or None.

    Args:
        hand_wrists: (N, 2) px, wrist keypoint of each detected hand.
        body_image: (8, 2) px, the patient's pose.
        visibility: (8,) pose visibilities.
        hand: tested side.
        shoulder_width_px: the patient's shoulder width, sets the distance scale.
        hand_mcps: (N, 2) px, middle-finger MCP of each detected hand: with it, the hand that
            continues the forearm wins (cost = distance / shoulder width + ``forearm_weight``
            * (1 - cos) of the palm vs elbow -> wrist angle); without it, the nearest.
        previous: (2,) px, the tested hand's wrist on the previous frame, when it was found
            (the caller stops giving it after ``hold_frames`` frames held away from the pose
            wrist). MediaPipe Pose, a whole-body model at low resolution, can move the patient's
            wrist onto a neighbour's hand raised or gripping next to hers (composite B, issue
            10), while a hand does not move ``max_step`` shoulder widths in a frame. So when
            some hand continues the track (within ``max_step`` of ``previous``), only such
            hands are candidates, however far the pose wrist went; the cost above picks among
            them (duplicate readings of one hand, or two hands both close to the track).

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
    scale = max(shoulder_width_px, 1.0)
    ok = (d_tested <= d_other) & (d_tested <= params.max_hand_gap * scale)
    cost = d_tested / scale
    elbow = body_image[BODY_INDEX[f"{hand}_elbow"]]
    if hand_mcps is not None and np.isfinite(elbow).all():
        forearm = body_image[tested] - elbow
        cos = forearm_cos(forearm, hand_mcps - hand_wrists)
        # A pose wrist stuck on a brace or a sleeve lags behind the hand: a hand further on
        # along the forearm line, pointing the same way, is still the patient's.
        u = forearm / max(float(np.linalg.norm(forearm)), 1e-9)
        rel = (hand_wrists - body_image[tested]) / scale
        along, across = rel @ u, np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
        further_on = (
            (along >= 0)
            & (along <= params.along_reach)
            & (across <= params.along_width)
            & (cos >= params.along_cos)
        )
        ok = (d_tested <= d_other) & ((d_tested <= params.max_hand_gap * scale) | further_on)
        ok &= cos >= params.min_forearm_cos
        cost = cost + params.forearm_weight * (1.0 - cos)
    if previous is not None and np.isfinite(previous).all():
        step = np.linalg.norm(hand_wrists - previous, axis=1) / scale
        follows = (d_tested <= d_other) & (step <= params.max_step)
        if hand_mcps is not None and np.isfinite(elbow).all():
            follows &= cos >= params.min_forearm_cos
        if follows.any():
            ok = follows
    if not ok.any():
        return None
    return int(np.argmin(np.where(ok, cost, np.inf)))


def forearm_cos(forearm: np.ndarray, palms: np.ndarray) -> np.ndarray:
    """Cosine between the forearm (2,) and each palm direction (N, 2); 0 where either is ~0."""
    f = forearm / max(float(np.linalg.norm(forearm)), 1e-9)
    n = np.linalg.norm(palms, axis=1)
    cos = (palms @ f) / np.maximum(n, 1e-9)
    return np.where((n > 1e-6) & (np.linalg.norm(forearm) > 1e-6), cos, 0.0)


def hand_crop_box(
    body_image: np.ndarray,
    visibility: np.ndarray,
    hand: Hand,
    shoulder_width_px: float,
    image_size: tuple[int, int],
    params: SelectionParams | None = None,
    widen: float = 1.0,
) -> tuple[int, int, int, int] | None:
    """The image square in which to look for the tested hand, from a (previous) pose
    (``widen`` times larger while the hand is lost).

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
    return square_around(centre, params.hand_crop * widen * shoulder_width_px, image_size)


def square_around(
    centre: np.ndarray, side: float, image_size: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) px of a square of ``side`` px (at least 96) centred on ``centre`` (2,),
    clipped to the image; None when the clipped square is under 32 px or centre is NaN."""
    if not np.isfinite(centre).all():
        return None
    half = max(0.5 * side, 48.0)
    w, h = image_size
    x0, y0 = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
    x1, y1 = int(min(w, centre[0] + half)), int(min(h, centre[1] + half))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return None
    return x0, y0, x1, y1


def reacquire_box(
    wrist: np.ndarray,
    elbow: np.ndarray,
    knuckles: np.ndarray | None,
    image_size: tuple[int, int],
) -> tuple[int, int, int, int] | None:
    """A tight square on the hand, from the pose alone, for when palm detection failed.

    As MediaPipe Holistic derives its hand region from the body: centred beyond the wrist along
    the hand (wrist -> the pose's index/pinky knuckle points; the forearm direction when those
    are missing), about three hand lengths wide, so the palm fills the palm detector's input.

    Args:
        wrist, elbow: (2,) px of the tested side.
        knuckles: (K, 2) px, the pose's index/pinky/thumb points of that hand (NaN rows ignored).
        image_size: (width, height) px.
    """
    if not (np.isfinite(wrist).all() and np.isfinite(elbow).all()):
        return None
    forearm = wrist - elbow
    reach = float(np.linalg.norm(forearm))
    pts = None if knuckles is None else knuckles[np.isfinite(knuckles).all(axis=1)]
    if pts is not None and len(pts):
        along = pts.mean(axis=0) - wrist
        length = max(float(np.linalg.norm(along)) * 2.2, 0.45 * reach)
    else:
        along, length = forearm, 0.55 * reach
    if length < 8:
        return None
    centre = wrist + 0.5 * length * along / max(float(np.linalg.norm(along)), 1e-9)
    half = 1.4 * length
    w, h = image_size
    x0, y0 = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
    x1, y1 = int(min(w, centre[0] + half)), int(min(h, centre[1] + half))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return None
    return x0, y0, x1, y1


INTERPOLATED = "hand interpolated"


def fill_hand_gaps(
    hand_local: np.ndarray, hand_image: np.ndarray, found: np.ndarray, max_gap: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bridge short gaps in the hand track by linear interpolation.

    Only runs of at most ``max_gap`` missing frames with a found frame on both sides are filled;
    the caller marks them and never counts them as measured.

    Args:
        hand_local: (T, 21, 3) metres, hand joints relative to the wrist; NaN where missing.
        hand_image: (T, 21, 2) px; NaN where missing.
        found: (T,) bool, frames with a measured hand.

    Returns:
        (hand_local, hand_image, filled (T,) bool): copies with the gaps filled.
    """
    local, image = hand_local.copy(), hand_image.copy()
    filled = np.zeros(len(found), dtype=bool)
    idx = np.flatnonzero(found)
    for a, b in itertools.pairwise(idx):
        gap = b - a - 1
        if 0 < gap <= max_gap:
            for k in range(a + 1, b):
                f = (k - a) / (b - a)
                local[k] = (1 - f) * hand_local[a] + f * hand_local[b]
                image[k] = (1 - f) * hand_image[a] + f * hand_image[b]
                filled[k] = True
    return local, image, filled


def bridge_hand_gaps(seq: PoseSequence, max_gap: int) -> PoseSequence:
    """Interpolate the tested hand over gaps of at most ``max_gap`` frames where the body was
    tracked, relative to the body's wrist. Filled frames keep hand_score 0 (so they are never
    valid) and their note says "hand interpolated" (``selection.fill_hand_gaps``)."""
    if max_gap <= 0 or len(seq) < 3:
        return seq
    wrist = seq.body_world[:, BODY_INDEX[f"{seq.hand}_wrist"]][:, None, :]
    found = np.isfinite(seq.hand_world).all(axis=(1, 2)) & (seq.hand_score > 0)
    local, image, filled = fill_hand_gaps(seq.hand_world - wrist, seq.hand_image, found, max_gap)
    filled &= np.isfinite(wrist[:, 0]).all(axis=1)
    if not filled.any():
        return seq
    notes = tuple(
        f"{INTERPOLATED} ({n or 'gap'}; not measured)" if f else n
        for n, f in zip(seq.notes, filled, strict=True)
    )
    hand_world = np.where(filled[:, None, None], local + wrist, seq.hand_world)
    hand_image = np.where(filled[:, None, None], image, seq.hand_image)
    return replace(seq, hand_world=hand_world, hand_image=hand_image, notes=notes)
