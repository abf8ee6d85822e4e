"""Forward kinematics of the synthetic subject: driving angles -> 3D body and hand keypoints.

World frame: x right (the camera's), y down along gravity, z forward away from the camera; the
subject sits at the origin (mid-hip) facing the camera (−z), so their right side is at −x.
Metres. Joints in ``pose.base`` order (8 body joints, 21 hand joints). SYNTHETIC DATA.
"""

from __future__ import annotations

import numpy as np

from worker.pipeline.pose.base import BODY_INDEX, J_HAND
from worker.pipeline.synth.movement import CHANNELS


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit component of v orthogonal to the unit vector ``axis`` (both (T, 3))."""
    return _unit(v - np.sum(v * axis, axis=-1, keepdims=True) * axis)


def _bend(u: np.ndarray, q: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Rotate unit u towards unit q (⊥ u) by ``deg`` (T,)."""
    r = np.radians(deg)[:, None]
    return np.cos(r) * u + np.sin(r) * q


def forward_kinematics(
    channels: np.ndarray, finger: np.ndarray, scale: float = 1.0, hand_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame keypoints of a seated subject whose RIGHT hand does the test.

    Args:
        channels: (T, 8) degrees in CHANNELS order (grips unused here).
        finger: (T, 14) finger flexions, FINGER_ANGLES order.
        scale, hand_scale: body and hand size factors.

    Returns:
        body (T, 8, 3) and hand (T, 21, 3), metres, world frame (module docstring), mid-hip at
        the origin. By construction the elbow and finger angles that ``kinematics`` measures
        equal the inputs, the wrist angle equals the wrist flexion, and shoulder and trunk are
        within a few degrees of theirs.
    """
    T = len(channels)
    c = {name: channels[:, i] for i, name in enumerate(CHANNELS)}
    th, la = np.radians(c["trunk"]), np.radians(c["lean"])
    fwd0 = np.array([0.0, 0.0, -1.0])
    left0 = np.array([1.0, 0.0, 0.0])
    up = _unit(
        np.cos(th)[:, None] * np.array([0.0, -1.0, 0.0])
        + np.sin(th)[:, None] * fwd0
        - np.sin(la)[:, None] * left0  # + lean = towards the tested (right) side
    )
    left = _perp(np.broadcast_to(left0, (T, 3)), up)
    fwd = np.cross(left, up)
    out = -left  # the right arm's outward direction
    hip_half, sh_half, trunk_len = 0.13 * scale, 0.18 * scale, 0.48 * scale
    l_upper, l_fore = 0.30 * scale, 0.26 * scale
    mid_sh = trunk_len * up
    r_sh, l_sh = mid_sh - sh_half * left, mid_sh + sh_half * left
    a, p = np.radians(c["shoulder"])[:, None], np.radians(c["plane"])[:, None]
    upper = _unit(np.cos(a) * -up + np.sin(a) * (np.cos(p) * fwd + np.sin(p) * out))
    r_el = r_sh + l_upper * upper
    fore = _bend(upper, _perp(fwd + 0.6 * up - 0.3 * out, upper), c["elbow"])
    r_wr = r_el + l_fore * fore
    palmar0 = _unit(-up - 0.2 * out)
    palm = _bend(fore, _perp(palmar0, fore), c["wrist"])
    palmar = _perp(palmar0, palm)
    thumb_side = _unit(np.cross(palm, palmar))
    # Non-tested arm resting on the table.
    l_el = l_sh + l_upper * _unit(-0.8 * up + 0.5 * fwd + 0.15 * left)
    l_wr = l_el + l_fore * _unit(fwd + 0.2 * up - 0.3 * left)
    hips = np.broadcast_to([[-hip_half, 0.0, 0.0], [hip_half, 0.0, 0.0]], (T, 2, 3))
    body = np.stack([l_sh, r_sh, l_el, r_el, l_wr, r_wr, hips[:, 1], hips[:, 0]], axis=1)

    hs = hand_scale * scale
    hand = np.zeros((T, J_HAND, 3))
    hand[:, 0] = r_wr
    # (spread angle towards the thumb, MCP distance, phalanx lengths) per finger.
    fingers = [
        (12.0, 0.092, (0.045, 0.027, 0.022)),
        (0.0, 0.095, (0.049, 0.030, 0.024)),
        (-11.0, 0.088, (0.045, 0.028, 0.023)),
        (-22.0, 0.080, (0.035, 0.022, 0.020)),
    ]
    for f, (spread, dist, lengths) in enumerate(fingers):
        w = np.radians(spread)
        u0 = _unit(np.cos(w) * palm + np.sin(w) * thumb_side)
        q = _perp(palmar, u0)
        j0 = 5 + 4 * f
        hand[:, j0] = r_wr + hs * dist * u0
        total = np.zeros(T)
        for seg in range(3):
            total = total + finger[:, 3 * f + seg]
            hand[:, j0 + seg + 1] = hand[:, j0 + seg] + hs * lengths[seg] * _bend(u0, q, total)
    hand[:, 1] = r_wr + hs * 0.03 * _unit(0.6 * palm + 0.8 * thumb_side)
    t0 = _unit(0.6 * palm + 0.6 * thumb_side + 0.4 * palmar)
    qt = _perp(palmar - thumb_side, t0)
    hand[:, 2] = hand[:, 1] + hs * 0.045 * t0
    hand[:, 3] = hand[:, 2] + hs * 0.032 * _bend(t0, qt, finger[:, 12])
    hand[:, 4] = hand[:, 3] + hs * 0.027 * _bend(t0, qt, finger[:, 12] + finger[:, 13])
    return body, hand


# Body joint order with left and right swapped (left_shoulder <-> right_shoulder, ...).
_MIRROR_BODY = [BODY_INDEX[n.replace("left", "@").replace("right", "left").replace("@", "right")]
                for n in BODY_INDEX]  # fmt: skip


def mirror(body: np.ndarray, hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swap sides: x -> −x and left/right body joints (the hand becomes a left hand).

    Args:
        body: (T, 8, 3) world metres; hand: (T, 21, 3) world metres.

    Returns:
        The mirrored (body, hand), same shapes.
    """
    flip = np.array([-1.0, 1.0, 1.0])
    return body[:, _MIRROR_BODY] * flip, hand * flip
