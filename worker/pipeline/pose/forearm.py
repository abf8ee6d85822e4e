"""Does the hand found continue the patient's forearm (issue 10)?

Two checks between the hand model and the pose, shared by every backend: a hand slid down the
forearm is refused (``off_forearm``), and a hand found on the forearm vouches for a wrist and
elbow the pose only half sees (``arm_seen_by_hand``). Pure geometry on 2D image keypoints.
"""

from __future__ import annotations

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX, Hand
from worker.pipeline.pose.selection import SelectionParams, forearm_cos

OFF_FOREARM = "hand off the forearm"


def off_forearm(
    hand_wrist: np.ndarray,
    body_image: np.ndarray,
    hand: Hand,
    params: SelectionParams | None = None,
) -> str:
    """Why the hand found does not continue the pose forearm ("" when it does).

    A hand model fitted to a covered fist can slide its whole hand down the forearm: under a
    bar across the fingers or a block in the grasp of a thumbs-up fist its wrist sat 0.2-0.5
    forearm lengths behind the pose wrist (toward the elbow), the real one 0.1-0.8 ahead
    (bench_people, thumbs 4.5-7.5 and H3 thumbs). On the tuned occlusion clips all 115 hands
    this refused lay over 0.8 palm lengths from the clean clip's hand, and on every tuned clip
    the real hand lay at most 0.15 behind; on the composite of test_people_real one real hand,
    raised fast past a lagging pose wrist, lay 0.25 behind. Further on along the forearm is
    allowed (a pose wrist stuck on a brace lags behind the hand). The backend empties the
    frame's hand but keeps following it, so a wrong refusal costs that frame only.

    Args:
        hand_wrist: (2,) px, the found hand's wrist; body_image: (8, 2) px, the pose.

    Returns:
        "" or the reason, for the frame's note.
    """
    params = params or SelectionParams()
    wrist = body_image[BODY_INDEX[f"{hand}_wrist"]]
    forearm = wrist - body_image[BODY_INDEX[f"{hand}_elbow"]]
    length = float(np.linalg.norm(forearm))
    if not (np.isfinite(hand_wrist).all() and np.isfinite(forearm).all() and length > 1e-6):
        return ""
    along = float((hand_wrist - wrist) @ forearm) / length**2  # forearm lengths, + = on
    if along >= -params.max_behind:
        return ""
    return (f"{OFF_FOREARM} (its wrist {-along:.2f} forearm lengths behind the pose wrist); "
            "hand not measured")  # fmt: skip


ARM_FROM_HAND = "arm visibility from the hand found on it"


def arm_seen_by_hand(
    visibility: np.ndarray,
    body_image: np.ndarray,
    hand_image: np.ndarray,
    score: float,
    hand: Hand,
    shoulder_width_px: float,
    params: SelectionParams | None = None,
) -> np.ndarray:
    """(8,) visibilities, the tested wrist's and elbow's raised to ``min_visibility`` where the
    hand model confirms the arm: a confident hand (``score`` >= 0.5) whose wrist is within
    ``max_hand_gap`` shoulder widths of the pose wrist, not pointing back along the forearm
    (palm vs elbow -> wrist cosine >= ``min_forearm_cos``, as ``pick_tested_hand`` asks; a
    thumbs-up fist's palm lies across its forearm) and not slid down it (``off_forearm``, which
    the caller has applied). Only joints the pose still half sees (>= 0.6 ``min_visibility``,
    the rule ``pick_tested_hand`` applies to the wrist) are raised. Why: a brace over the
    forearm drops the pose's wrist and elbow visibilities to 0.43-0.50 on thumbs-up clips whose
    elbow is below the picture, where the hand model finds the hand where the clean clip has it
    (bench_people: thumbs 4.5-7.5, H3 thumbs light brace).

    Args:
        visibility: (8,); body_image: (8, 2) px; hand_image: (21, 2) px, the hand found.
    """
    params = params or SelectionParams()
    wi, ei = BODY_INDEX[f"{hand}_wrist"], BODY_INDEX[f"{hand}_elbow"]
    forearm = body_image[wi] - body_image[ei]
    gap = float(np.linalg.norm(hand_image[0] - body_image[wi]))
    cos = float(forearm_cos(forearm, (hand_image[9] - hand_image[0])[None])[0])
    out = visibility.copy()
    if (
        params.arm_from_hand
        and score >= 0.5
        and gap <= params.max_hand_gap * shoulder_width_px
        and cos >= params.min_forearm_cos
    ):
        for j in (wi, ei):
            if params.min_visibility * 0.6 <= out[j] < params.min_visibility:
                out[j] = params.min_visibility
    return out
