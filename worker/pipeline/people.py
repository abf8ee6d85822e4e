"""Every person in view, and which one is the patient (issue 10; DESIGN §3.3).

Runs on a few frames sampled over the clip, never on every frame:

    faces (MediaPipe full-range face detection)  +  MediaPipe Pose, run again and again on the
    frame with every head found so far greyed out (its detector keys on a head, so each run
    finds the next person; meant for a face turned away, which the face detector misses: no
    clip with a turned face was at hand to measure it)
        -> one head per person -> Pose on a crop around each head, the other heads greyed
        -> a skeleton per person -> people grouped across the sampled frames.

Measured on composites of real people side by side (tests/pipeline/test_people_real.py,
bench/bench_people.py): Pose on the whole frame merges two people who overlap (its shoulder
midpoint landed between them), so it only proposes heads; the face detector found both frontal
faces on every sampled frame. OpenCV's detectors were not used: its HOG people detector is
trained on whole standing bodies (not measured here), and its Haar face cascade fired on
equipment and a window on the issue's clinic clips.

Choosing the patient: the person seated behind the BBT box when the calibration located the
box ("behind_box"); else the most frontal, central and largest ("frontal_central_largest"),
scored on every sample; ``margin`` says how clear that choice was (0 = a tie or a lead that
flips between samples, 1 = nobody else in view). See ``pose.choice``.

Coordinates: (x, y) pixels of the recording (upright), boxes (x0, y0, x1, y1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from worker.pipeline.pose.choice import choose_patient, typical

log = logging.getLogger(__name__)

Box = tuple[float, float, float, float]
GREY = 128
# MediaPipe Pose landmark numbers.
_NOSE, _EARS, _SHOULDERS, _HIPS = 0, (7, 8), (11, 12), (23, 24)
_HEAD = tuple(range(11))


@dataclass(frozen=True)
class Person:
    """One person on one frame.

    Attributes:
        box: body box px (visible landmarks, padded; the head box when Pose found no body).
        head: head box px.
        shoulders: (2,) shoulder midpoint px, NaN when no skeleton was found.
        shoulder_width: px, NaN when no skeleton.
        frontal: in [0, 1], 1 = nose midway between the shoulders with both shoulders seen.
        face_score: the face detector's score for this head (0 = not found by it).
    """

    box: Box
    head: Box
    shoulders: np.ndarray
    shoulder_width: float
    frontal: float
    face_score: float = 0.0

    def scaled(self, s: float) -> Person:
        """The same person in pixels multiplied by ``s``."""
        return Person(
            tuple(v * s for v in self.box),  # type: ignore[arg-type]
            tuple(v * s for v in self.head),  # type: ignore[arg-type]
            self.shoulders * s,
            self.shoulder_width * s,
            self.frontal,
            self.face_score,
        )

    @property
    def centre(self) -> np.ndarray:
        """(2,) px: the shoulder midpoint, else the middle below the head."""
        if np.isfinite(self.shoulders).all():
            return self.shoulders
        x0, y0, x1, y1 = self.head
        return np.array([(x0 + x1) / 2, y1 + 0.6 * (y1 - y0)])

    @property
    def scale_px(self) -> float:
        """A body-size length in px: shoulder width, else 1.8 head widths."""
        if np.isfinite(self.shoulder_width) and self.shoulder_width > 1:
            return float(self.shoulder_width)
        return 1.8 * (self.head[2] - self.head[0])


@dataclass
class Track:
    """One person across the sampled frames: ``at[k]`` is the detection on sample k or None."""

    at: list[Person | None]

    def seen(self) -> list[int]:
        return [k for k, p in enumerate(self.at) if p is not None]

    def last(self) -> Person:
        return next(p for p in reversed(self.at) if p is not None)


@dataclass(frozen=True)
class PeopleResult:
    """People found in a recording and the patient chosen.

    Attributes:
        sample_times_s: (K,) seconds of the sampled frames.
        tracks: one per person, detections per sample (recording px).
        patient: index into ``tracks`` of the patient, None when nobody was found.
        rule: "behind_box" | "frontal_central_largest" | "only_person" | "chosen_by_user" |
            "none".
        margin: in [0, 1], how clear the choice was (1 = one person only).
        frame_index: which sample is the representative frame; frame: that frame (H, W, 3)
            uint8 at the model size, ``frame_scale`` = its size / the recording's size.
        scores: per-track score under the rule that decided.
        decided_by, wins: the cue that gave the lead and how consistently the patient led on
            the sampled frames (``pose.choice.Choice``).
    """

    sample_times_s: np.ndarray
    tracks: list[Track]
    patient: int | None
    rule: str
    margin: float
    frame_index: int
    frame: np.ndarray | None = None
    frame_scale: float = 1.0
    scores: list[float] = field(default_factory=list)
    decided_by: str = ""
    wins: float = 1.0

    def on_frame(self, i: int) -> Person | None:
        """Track ``i`` on the representative frame (its nearest sighting when not seen there)."""
        t = self.tracks[i]
        if t.at[self.frame_index] is not None:
            return t.at[self.frame_index]
        seen = t.seen()
        if not seen:
            return None
        k = min(seen, key=lambda s: abs(s - self.frame_index))
        return t.at[k]


class Detector:
    """MediaPipe face detection (full-range) + Pose in still-image mode (models in the wheel)."""

    def __init__(self, max_people: int = 4) -> None:
        import mediapipe as mp

        self.max_people = max_people
        self._faces = mp.solutions.face_detection.FaceDetection(
            model_selection=1, min_detection_confidence=0.5
        )
        self._pose = mp.solutions.pose.Pose(
            static_image_mode=True, model_complexity=1, min_detection_confidence=0.5
        )

    def close(self) -> None:
        self._faces.close()
        self._pose.close()

    def _landmarks(self, rgb: np.ndarray) -> np.ndarray | None:
        """(33, 3) [x px, y px, visibility] of the one person Pose finds, or None."""
        res = self._pose.process(np.ascontiguousarray(rgb))
        if res.pose_landmarks is None:
            return None
        h, w = rgb.shape[:2]
        return np.array([(p.x * w, p.y * h, p.visibility) for p in res.pose_landmarks.landmark])

    def detect(self, rgb: np.ndarray) -> list[Person]:
        """Everyone on one frame (H, W, 3) uint8 RGB; px of that frame."""
        h, w = rgb.shape[:2]
        heads: list[tuple[Box, float]] = []
        for d in self._faces.process(rgb).detections or []:
            b = d.location_data.relative_bounding_box
            box = (b.xmin * w, b.ymin * h, (b.xmin + b.width) * w, (b.ymin + b.height) * h)
            heads.append((pad(box, 0.25, (w, h)), float(d.score[0])))
        # Pose proposes heads the face detector missed (turned faces): grey out what is known.
        for _ in range(self.max_people):
            lm = self._landmarks(grey_out(rgb, [b for b, _ in heads]))
            if lm is None:
                break
            head = head_box(lm, (w, h))
            if head is None or any(overlap(head, b) > 0.3 for b, _ in heads):
                break
            heads.append((head, 0.0))
        people = []
        for i, (head, score) in enumerate(heads[: self.max_people]):
            others = [b for j, (b, _) in enumerate(heads) if j != i]
            people.append(self._person(rgb, head, others, score))
        return people

    def _person(self, rgb: np.ndarray, head: Box, others: list[Box], score: float) -> Person:
        """Pose on a crop around one head (others greyed): that person's skeleton."""
        h, w = rgb.shape[:2]
        hw = head[2] - head[0]
        cx = 0.5 * (head[0] + head[2])
        around = (cx - 3.2 * hw, head[1] - 0.6 * hw, cx + 3.2 * hw, head[3] + 6 * hw)
        crop = clip_box(around, (w, h))
        x0, y0, x1, y1 = (int(v) for v in crop)
        lm = self._landmarks(grey_out(rgb, others)[y0:y1, x0:x1])
        if lm is not None:
            lm[:, :2] += (x0, y0)
            nose = lm[_NOSE, :2]
            if not inside(nose, pad(head, 0.5, (w, h))):
                lm = None  # Pose locked onto someone else in the crop
        if lm is None:
            body = clip_box((head[0] - hw, head[1], head[2] + hw, head[3] + 3 * hw), (w, h))
            return Person(body, head, np.full(2, np.nan), float("nan"), 0.5, score)
        ls, rs = lm[_SHOULDERS[0], :2], lm[_SHOULDERS[1], :2]
        width = float(np.linalg.norm(ls - rs))
        mid = 0.5 * (ls + rs)
        # The outline: head and trunk, arms' width either side (never the union of every
        # landmark: one on a neighbour's arm would stretch it over both people).
        hips = lm[list(_HIPS)]
        low = max([float(mid[1]) + 1.5 * width, *(float(y) for _, y, v in hips if v > 0.5)])
        body = clip_box((mid[0] - 0.9 * width, head[1], mid[0] + 0.9 * width, low), (w, h))
        vis = float(min(lm[_SHOULDERS[0], 2], lm[_SHOULDERS[1], 2]))
        off = abs(float(lm[_NOSE, 0] - mid[0])) / max(0.5 * width, 1.0)
        frontal = float(np.clip(1.0 - off, 0.0, 1.0)) * vis
        return Person(body, head, mid, width, frontal, score)


def head_box(lm: np.ndarray, size: tuple[int, int]) -> Box | None:
    """A generous head box from Pose landmarks 0-10 (nose, eyes, ears, mouth), px."""
    pts = lm[list(_HEAD), :2]
    if not np.isfinite(pts).all():
        return None
    ls, rs = lm[_SHOULDERS[0], :2], lm[_SHOULDERS[1], :2]
    ears = float(np.linalg.norm(lm[_EARS[0], :2] - lm[_EARS[1], :2]))
    side = max(1.6 * ears, 0.45 * float(np.linalg.norm(ls - rs)), 16.0)
    c = pts.mean(axis=0)
    return clip_box((c[0] - side / 2, c[1] - 0.6 * side, c[0] + side / 2, c[1] + 0.5 * side), size)


def group(samples: list[list[Person]]) -> list[Track]:
    """People across sampled frames: each detection joins the track whose last sighting is
    nearest (within 1.2 body lengths), else starts a new one. Tracks ordered by first sighting."""
    tracks: list[Track] = []
    for k, people in enumerate(samples):
        free = list(range(len(tracks)))
        for p in sorted(people, key=lambda q: -q.scale_px):
            best, best_d = None, np.inf
            for i in free:
                last = tracks[i].last()
                d = float(np.linalg.norm(last.centre - p.centre)) / max(last.scale_px, 1.0)
                if d < best_d:
                    best, best_d = i, d
            if best is not None and best_d < 1.2:
                tracks[best].at[k] = p
                free.remove(best)
            else:
                tracks.append(Track([None] * len(samples)))
                tracks[-1].at[k] = p
    return tracks


def find_people(
    frames: list[tuple[float, np.ndarray, float]],
    image_size: tuple[int, int],
    box_px: np.ndarray | None = None,
    person: int | None = None,
    person_at: tuple[float, float] | None = None,
    detector: Detector | None = None,
) -> PeopleResult:
    """Detect, group and choose, from sampled frames.

    Args:
        frames: (time s, rgb (H, W, 3) uint8, scale = rgb size / recording size) per sample.
        image_size: (width, height) of the recording, px.
        box_px: (4, 2) BBT box outline in recording px, when known.
        person: the user's choice, an index into the people found (as in people.json).
        person_at: the user's choice as a point (x, y) in recording px: the person whose body
            box holds it (nearest centre when several or none).
    """
    det = detector or Detector()
    try:
        samples = [[p.scaled(1.0 / s) for p in det.detect(rgb)] for _, rgb, s in frames]
    finally:
        if detector is None:
            det.close()
    # A person is someone seen on at least two sampled frames (one sighting is too often a
    # chair back or a hand on the sampled frames of real clips) and not tiny next to the others.
    tracks = [t for t in group(samples) if len(t.seen()) >= min(2, len(frames))]
    if tracks:
        big = max(typical(t).scale_px for t in tracks)
        tracks = [t for t in tracks if typical(t).scale_px >= 0.25 * big]
    choice = choose_patient(tracks, image_size, box_px)
    idx, rule, margin = choice.index, choice.rule, choice.margin
    chosen = pick_person(tracks, person, person_at)
    if chosen is not None:
        idx, rule, margin = chosen, "chosen_by_user", 1.0
    counts = [len(p) for p in samples]
    rep = int(np.argmax(counts)) if counts else 0
    frame = frames[rep][1] if frames else None
    scale = frames[rep][2] if frames else 1.0
    decided_by = choice.decided_by if chosen is None else "user"
    return PeopleResult(np.array([t for t, _, _ in frames]), tracks, idx, rule, margin, rep,
                        frame, scale, choice.scores, decided_by, choice.wins)  # fmt: skip


def pick_person(
    tracks: list[Track], person: int | None, person_at: tuple[float, float] | None
) -> int | None:
    """The track the user chose by index or by a point; None when there is no usable choice."""
    if person is not None and 0 <= person < len(tracks):
        return person
    if person_at is None or not tracks:
        return None
    pt = np.asarray(person_at, dtype=float)
    people = [typical(t) for t in tracks]
    holding = [i for i, p in enumerate(people) if inside(pt, p.box)]
    pool = holding or list(range(len(people)))
    return min(pool, key=lambda i: float(np.linalg.norm(people[i].centre - pt)))


# ---- small box helpers (px) ----------------------------------------------------------------


def clip_box(b: Box, size: tuple[int, int]) -> Box:
    w, h = size
    return (max(0.0, b[0]), max(0.0, b[1]), min(float(w), b[2]), min(float(h), b[3]))


def pad(b: Box, frac: float, size: tuple[int, int]) -> Box:
    dx, dy = frac * (b[2] - b[0]), frac * (b[3] - b[1])
    return clip_box((b[0] - dx, b[1] - dy, b[2] + dx, b[3] + dy), size)


def inside(pt: np.ndarray, b: Box) -> bool:
    return bool(b[0] <= pt[0] <= b[2] and b[1] <= pt[1] <= b[3])


def overlap(a: Box, b: Box) -> float:
    """Intersection over the smaller box's area."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    small = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
    return iw * ih / max(small, 1e-6)


def grey_out(rgb: np.ndarray, boxes: list[Box]) -> np.ndarray:
    """A copy of ``rgb`` with each box filled grey (the frame itself when there are none)."""
    if not boxes:
        return rgb
    out = rgb.copy()
    for x0, y0, x1, y1 in boxes:
        out[int(y0) : int(np.ceil(y1)), int(x0) : int(np.ceil(x1))] = GREY
    return out
