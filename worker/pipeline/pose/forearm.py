"""Does the hand found continue the patient's forearm (issue 10)?

Checks between the hand model and the pose, shared by every backend: a hand slid down the
forearm is refused (``off_forearm``); a hand looked for again after that is taken only where it
continues the forearm and lies within reach of the last hand measured (``continues_forearm``,
``within_reach``); a hand found on the forearm vouches for a wrist and elbow the pose only half
sees (``arm_seen_by_hand``). Pure geometry on 2D image keypoints.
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


REDETECTED = "hand re-detected on the forearm"


def forearm_place(hand_image: np.ndarray, body_image: np.ndarray, hand: Hand) -> np.ndarray:
    """(along, across, cos, palm): where a hand found (21, 2) px lies on the pose forearm.

    ``along``: its wrist past the pose wrist along elbow -> wrist (forearm lengths, + = on);
    ``across``: its wrist's distance off that line (forearm lengths); ``cos``: its palm
    (wrist -> middle MCP) vs the forearm direction; ``palm``: the palm's length (px). NaN
    where the pose forearm is not placed.
    """
    wrist = body_image[BODY_INDEX[f"{hand}_wrist"]]
    forearm = wrist - body_image[BODY_INDEX[f"{hand}_elbow"]]
    length = float(np.linalg.norm(forearm))
    palm = hand_image[9] - hand_image[0]
    if not (np.isfinite(forearm).all() and length > 1e-6 and np.isfinite(hand_image).all()):
        return np.full(4, np.nan)
    rel = (hand_image[0] - wrist) / length
    u = forearm / length
    cos = float(forearm_cos(forearm, palm[None])[0])
    return np.array([rel @ u, abs(rel[0] * u[1] - rel[1] * u[0]), cos, np.linalg.norm(palm)])


def continues_forearm(
    hand_image: np.ndarray,
    body_image: np.ndarray,
    hand: Hand,
    palm_px: float | None,
    params: SelectionParams | None = None,
) -> str:
    """Why a hand re-detected after an ``off_forearm`` refusal is not taken ("" when it is).

    The re-detection looks again where the pose puts the hand, with palm detection forced at a
    low confidence; what it finds there may be the covered fist's real hand or another wrong
    fit (the same slid fit, a flipped hand, the other person's hand gripping the wrist), so it
    is taken only where the geometry says it continues this forearm: its wrist at most
    ``max_behind`` behind and ``redetect_ahead`` ahead of the pose wrist along the forearm and
    at most ``redetect_across`` off its line (forearm lengths), its palm not pointing back up
    the forearm (cosine >= ``min_forearm_cos``, as ``pick_tested_hand`` asks) and its length
    within ``redetect_palm`` times the hand's recent one (``palm_px``; none known: refused).
    Measured on the tuning occlusion rows with a bar or a block (bench_people: thumbs 4.5-7.5
    and H3 thumbs; 131 hands found this way): the 108 within 0.8 palm lengths of the clean
    clip's hand lay 0.1-1.1 forearm lengths ahead (a pose wrist on a covered fist lags), palms
    0.05-1.4 times the recent length (a fist seen end-on foreshortens it); the 23 others lay as
    near the line (0.03-0.38 off it) as the real ones (0-0.43), so the line is held tight (0.15:
    45 real ones and 4 others within it, those 0.35 behind or 0.78-0.88 ahead). A thin margin,
    chosen on those rows, where no hand taken lay over 0.8 palm lengths from the clean one.

    Args:
        hand_image: (21, 2) px, the hand re-detected; body_image: (8, 2) px, the pose.
        palm_px: the tested hand's recent palm length (wrist -> middle MCP), px.

    Returns:
        "" or the reason.

    Example:
        >>> body = np.zeros((8, 2)); body[BODY_INDEX["right_elbow"]] = (0, 0)
        >>> body[BODY_INDEX["right_wrist"]] = (0, 100)
        >>> on = np.zeros((21, 2)); on[:, 1] = 130 + np.arange(21)  # palm 9 px, going on
        >>> continues_forearm(on, body, "right", 10.0)
        ''
        >>> continues_forearm(on + (40, 0), body, "right", 10.0)
        'wrist 0.40 forearm lengths off the forearm'
    """
    params = params or SelectionParams()
    along, across, cos, palm = forearm_place(hand_image, body_image, hand)
    if not np.isfinite([along, across, cos, palm]).all():
        return "forearm not placed"
    if palm_px is None or not palm_px > 0:
        return "no recent palm length"
    lo, hi = params.redetect_palm
    if not -params.max_behind <= along <= params.redetect_ahead:
        return f"wrist {along:.2f} forearm lengths along the forearm"
    if across > params.redetect_across:
        return f"wrist {across:.2f} forearm lengths off the forearm"
    if cos < params.min_forearm_cos:
        return f"palm at cosine {cos:.2f} to the forearm"
    if not lo * palm_px <= palm <= hi * palm_px:
        return f"palm {palm / palm_px:.2f} times its recent length"
    return ""


def within_reach(
    hand_wrist: np.ndarray,
    last_wrist: np.ndarray | None,
    frames: int,
    shoulder_width_px: float,
    params: SelectionParams | None = None,
) -> str:
    """Why a hand re-detected is out of reach of the last hand measured ("" when within).

    A hand moves at most ``max_step`` shoulder widths a frame (``pick_tested_hand``), so one
    re-detected ``frames`` frames after the last measured hand lies within ``frames *
    max_step`` of it. Why: where the pose wrist jumps onto a neighbour's hand (composites A
    and B of bench_people), the patient's own hand is refused as behind that wrist, and the
    re-detection around the wrist finds the neighbour's hand, on the forearm line the pose drew
    (0.0-0.13 forearm lengths off it) and 0.6-0.7 shoulder widths from the patient's hand.

    Args:
        hand_wrist, last_wrist: (2,) px; frames: frames since ``last_wrist`` (>= 1).
    """
    params = params or SelectionParams()
    if last_wrist is None or not np.isfinite(last_wrist).all():
        return "no hand measured before"
    step = float(np.linalg.norm(hand_wrist - last_wrist)) / max(shoulder_width_px, 1.0)
    if step > params.max_step * max(frames, 1):
        return f"wrist {step:.2f} shoulder widths from the last hand, {frames} frames before"
    return ""
