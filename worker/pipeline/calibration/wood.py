"""The default box segmenter: a wood-colour prior, and a small learned mask where it fails.

What a clinic's plain wooden BBT box looks like: a hue/saturation band that adapts to the
camera's colour cast, the most saturated component in it, holes filled. It labels box pixels
REST (2); the front face (1) comes from the fitted box model (``pointmap``). On a wooden table
the band takes the table with the box (a component that covers much of the frame or runs
along its edges): there the learned mask (``boxnet``) is used instead. The learned mask also
wins where it finds a box and the colour mask disagrees with it (a wood-coloured carton beside
the box taken instead of it or merged with it, a dark or shaded box broken into pieces).
Registered as the ``wood_color`` segmenter (``masks.create_segmenter``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from worker.pipeline.calibration.masks import REST


@dataclass(frozen=True)
class WoodColorParams:
    """Colour band of a plain wooden BBT box (OpenCV HSV: hue 0-180, sat/value 0-255).

    Attributes:
        hue: the hue range wood can take under any white balance; the band actually used is
            ``hue_half_width`` either side of the most common hue inside it (adapts to the
            camera's colour cast).
        hue_half_width: half width of that band.
        sat: saturation range; min_value: darkest accepted pixel.
        work_px: frames are segmented at this long side, then scaled back.
        open_px, close_px: morphological opening / closing kernel at work size.
        table_area_frac, table_edges: a colour mask covering more than this fraction of the
            frame, or touching at least this many of its four edges, is taken for a table.
        learned_fallback: use ``boxnet``'s mask where the colour mask looks like a table, or
            where the net finds a box (at least ``learned_min_area_frac`` of the frame) that the
            colour mask overlaps with an IoU below ``learned_agreement``.
    """

    hue: tuple[int, int] = (6, 30)
    hue_half_width: int = 6
    sat: tuple[int, int] = (50, 225)
    min_value: int = 40
    work_px: int = 320
    open_px: int = 3
    close_px: int = 5
    table_area_frac: float = 0.5
    table_edges: int = 3
    learned_fallback: bool = True
    # Chosen on tuning scenes 0-79 of ``scenes.WIDE`` (160 frames): the net's mask alone had
    # IoU >= 0.85 with the true box on every frame, the colour mask on 136; switching to the
    # net below 0.85 agreement left none under 0.85 and made no frame worse than the colour
    # mask by more than 0.02 (0.90 did, on 2).
    learned_agreement: float = 0.85
    learned_min_area_frac: float = 0.002


class WoodColorSegmenter:
    """Box pixels by colour: the most saturated wood-coloured component, holes filled.

    Labels box pixels REST (2); it cannot tell the front face apart, the point-map source does.
    """

    name = "wood_color"

    def __init__(self, params: WoodColorParams | None = None) -> None:
        self.params = params or WoodColorParams()

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 in {0, 2}."""
        mask = segment_wood(rgb, self.params)
        if not self.params.learned_fallback:
            return mask
        from worker.pipeline.calibration.boxnet import segment_box_net

        learned = segment_box_net(rgb)
        return learned if prefer_learned(mask > 0, learned > 0, self.params) else mask


def in_wood_band(rgb: tuple[float, float, float], params: WoodColorParams) -> bool:
    """Whether one RGB colour (0-255) lies in the wood hue/saturation band (e.g. a table's:
    a wooden table is the colour prior's classic confusion)."""
    pixel = np.clip(np.array([[rgb]]), 0, 255).astype(np.uint8)
    hue, sat, _ = cv2.cvtColor(pixel, cv2.COLOR_RGB2HSV)[0, 0]
    return bool(params.hue[0] <= hue <= params.hue[1] and sat >= params.sat[0])


def looks_like_table(box: np.ndarray, params: WoodColorParams) -> bool:
    """Whether a (H, W) bool colour mask is more table than box: it covers much of the frame,
    or runs along most of its edges (a box, even a cut-off one, touches one or two)."""
    # counted, not averaged: the same fraction, a tenth of the time at 1080p (30 frames each)
    if np.count_nonzero(box) / box.size > params.table_area_frac:
        return True
    edges = (box[0], box[-1], box[:, 0], box[:, -1])
    return sum(bool(e.mean() > 0.05) for e in edges) >= params.table_edges


def prefer_learned(colour: np.ndarray, learned: np.ndarray, params: WoodColorParams) -> bool:
    """Whether the learned mask replaces the colour mask of a frame: the colour mask looks like
    a table, or the net found a box (a closed carton it does not take for one: then the colour
    mask stands) and the two masks disagree.

    Args:
        colour, learned: (H, W) bool masks of the colour prior and of ``boxnet``.
        params: the table test and the agreement threshold.
    """
    if looks_like_table(colour, params):
        return True
    if np.count_nonzero(learned) / learned.size < params.learned_min_area_frac:
        return False
    union = np.count_nonzero(colour | learned)
    agreement = np.count_nonzero(colour & learned) / union if union else 0.0
    return agreement < params.learned_agreement


def segment_wood(rgb: np.ndarray, params: WoodColorParams) -> np.ndarray:
    """Wood-colour box mask (see WoodColorSegmenter).

    Args:
        rgb: (H, W, 3) uint8 RGB frame.
        params: the colour band and working size.

    Returns:
        (H, W) uint8 in {0, 2}.

    Raises:
        ValueError: ``rgb`` is not (H, W, 3).
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    h, w = rgb.shape[:2]
    scale = min(1.0, params.work_px / max(h, w))
    small = cv2.resize(rgb, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV)
    lo = np.array([params.hue[0], params.sat[0], params.min_value], np.uint8)
    hi = np.array([params.hue[1], params.sat[1], 255], np.uint8)
    candidates = cv2.inRange(hsv, lo, hi)
    sel = candidates > 0
    sat_excess = hsv[..., 1][sel].astype(float) - params.sat[0]
    hist = np.bincount(hsv[..., 0][sel], weights=sat_excess, minlength=181)[: params.hue[1] + 1]
    if hist.sum() > 0:
        peak = int(np.argmax(np.convolve(hist, np.ones(5), mode="same")))
        lo[0] = max(params.hue[0], peak - params.hue_half_width)
        hi[0] = min(params.hue[1], peak + params.hue_half_width)
    m = cv2.inRange(hsv, lo, hi)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((params.open_px,) * 2, np.uint8))
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((params.close_px,) * 2, np.uint8))
    n, lab = cv2.connectedComponents(m, connectivity=8)
    if n <= 1:
        return np.zeros((h, w), np.uint8)
    # The box is the component with the most saturation above the floor (a pale wall or table
    # may pass the band in places, but weakly).
    excess = np.clip(hsv[..., 1].astype(float) - params.sat[0], 0, None)
    weight = np.bincount(lab.ravel(), weights=excess.ravel(), minlength=n)[1:]
    best = 1 + int(np.argmax(weight))
    m = (lab == best).astype(np.uint8) * np.uint8(255)
    m = fill_holes(m)
    big = cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) >= 128
    # uint8 throughout: np.where's int64 detour costs ~5 ms a 1080p frame (issue 11: time)
    return big.astype(np.uint8) * np.uint8(REST)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the background holes of a (H, W) uint8 0/255 mask (what is not reachable from
    outside); returns the filled (H, W) uint8 mask."""
    padded = np.pad(mask, 1)
    flood = padded.copy()
    ff = np.zeros((padded.shape[0] + 2, padded.shape[1] + 2), np.uint8)
    cv2.floodFill(flood, ff, (0, 0), (255,))
    holes = cv2.bitwise_not(flood)[1:-1, 1:-1]
    return mask | holes
