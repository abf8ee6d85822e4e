"""Feed the pose models the patient only, and check every frame that they stayed on the patient.

MediaPipe Pose is a single-person model: with a therapist beside the patient it may take either
(issue 10). So the frames it sees are a fixed crop centred on the patient's seat (the same crop
for the whole clip, so its trackers keep working), with the head of every other person found by
``worker.pipeline.people`` greyed out: Pose's person detector keys on a head, so whenever it
(re)starts, the only head it can find is the patient's. The patient's own head is never greyed.

A frame whose skeleton is nearer another person's place than the patient's, or far from the
patient's place, is not the patient: ``check`` names the reason and the frame becomes invalid.
Backend-agnostic: any ``PoseEstimator`` gets the view, and keypoints are mapped back here.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worker.pipeline import decode, people, video
from worker.pipeline.camera import Calibration
from worker.pipeline.people import GREY, Box, PeopleResult
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence

log = logging.getLogger(__name__)

NOT_PATIENT = "another person tracked (not the patient)"
AWAY = "tracked body away from the patient's place"


@dataclass(frozen=True)
class PatientView:
    """The patient's crop and the places of everyone, all in recording px.

    Attributes:
        crop: (x0, y0, x1, y1) may reach outside the image (filled grey there).
        hide: other people's head boxes, greyed.
        keep: the patient's head boxes, never greyed (they may overlap a neighbour's).
        times_s: (K,) sample times; patient_xy: (K, 2) the patient's shoulder midpoint per
            sample (NaN where unseen); others_xy: (M, K, 2) the same for the others.
        scale_px: the patient's shoulder width.
        max_away: how far (shoulder widths) the skeleton may be from the patient's place.
    """

    crop: Box
    hide: tuple[Box, ...]
    keep: tuple[Box, ...]
    times_s: np.ndarray
    patient_xy: np.ndarray
    others_xy: np.ndarray
    scale_px: float
    max_away: float = 1.5

    def prepare(self, rgb: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """The model's input from a frame at ``scale`` (frame size / recording size).

        Args:
            rgb: (H, W, 3) uint8 frame.
        Returns:
            (view (h, w, 3) uint8, offset (2,) px): frame px = view px + offset.
        """
        H, W = rgb.shape[:2]
        x0, y0, x1, y1 = (round(v * scale) for v in self.crop)
        view = np.full((y1 - y0, x1 - x0, 3), GREY, np.uint8)
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        view[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = rgb[sy0:sy1, sx0:sx1]
        saved = [(b, _cut(view, b, scale, (x0, y0)).copy()) for b in self.keep]
        for b in self.hide:
            _cut(view, b, scale, (x0, y0))[:] = GREY
        for b, pixels in saved:
            _cut(view, b, scale, (x0, y0))[:] = pixels
        return view, np.array([x0, y0], dtype=float)

    def check(self, body_image: np.ndarray, time_s: float) -> str:
        """Empty when the skeleton (8, 2) recording px is the patient's at ``time_s``, else why
        not."""
        ls, rs = BODY_INDEX["left_shoulder"], BODY_INDEX["right_shoulder"]
        mid = 0.5 * (body_image[ls] + body_image[rs])
        if not np.isfinite(mid).all():
            return ""
        d_patient = float(np.linalg.norm(mid - _at(self.times_s, self.patient_xy, time_s)))
        for xy in self.others_xy:
            where = _at(self.times_s, xy, time_s)
            if np.isfinite(where).all() and np.linalg.norm(mid - where) < d_patient:
                return NOT_PATIENT
        if d_patient > self.max_away * self.scale_px:
            return AWAY
        return ""


def _cut(view: np.ndarray, b: Box, scale: float, origin: tuple[int, int]) -> np.ndarray:
    """The part of ``view`` under box ``b`` (recording px), as a writable slice."""
    h, w = view.shape[:2]
    x0 = min(max(int(b[0] * scale) - origin[0], 0), w)
    y0 = min(max(int(b[1] * scale) - origin[1], 0), h)
    x1 = min(max(int(np.ceil(b[2] * scale)) - origin[0], 0), w)
    y1 = min(max(int(np.ceil(b[3] * scale)) - origin[1], 0), h)
    return view[y0:y1, x0:x1]


def _at(times: np.ndarray, xy: np.ndarray, t: float) -> np.ndarray:
    """(2,) position at time ``t``, interpolated between the samples where it was seen."""
    ok = np.isfinite(xy).all(axis=1)
    if not ok.any():
        return np.full(2, np.nan)
    return np.array([np.interp(t, times[ok], xy[ok, i]) for i in range(2)])


def _torso(p: people.Person, half: float) -> Box:
    """The upper trunk: ``half`` shoulder widths either side of the shoulder midpoint, from just
    above the shoulders to 0.8 shoulder widths below them. Hiding a neighbour's shoulders keeps
    Pose from joining two people into one skeleton (seen on the side-by-side composites); the
    table and the hands below are never hidden."""
    c, s = p.centre, p.scale_px
    return (float(c[0] - half * s), float(c[1] - 0.25 * s), float(c[0] + half * s),
            float(c[1] + 0.8 * s))  # fmt: skip


def patient_view(result: PeopleResult, image_size: tuple[int, int]) -> PatientView | None:
    """The view that follows ``result``'s patient (None when there is no patient)."""
    if result.patient is None:
        return None
    tracks = result.tracks
    mine = [p for p in tracks[result.patient].at if p is not None]
    scale = float(np.median([p.scale_px for p in mine]))
    cx = float(np.median([p.centre[0] for p in mine]))
    top = min(p.head[1] for p in mine) - 0.3 * scale
    # Centred on the patient (so a model that starts with the most central person starts on
    # them), wide enough for the arms' reach across the box (BBT: about 2 shoulder widths
    # each side of the trunk's middle), down to the table.
    crop = (cx - 2.0 * scale, top, cx + 2.0 * scale, float(image_size[1]))

    def places(i: int) -> np.ndarray:
        return np.array(
            [p.centre if p is not None else np.full(2, np.nan) for p in tracks[i].at], float
        )

    others = [i for i in range(len(tracks)) if i != result.patient]
    return PatientView(
        crop=crop,
        hide=tuple(
            b
            for i in others
            for p in tracks[i].at
            if p is not None
            for b in (p.head, _torso(p, 0.6))
        ),
        keep=tuple(b for p in mine for b in (p.head, _torso(p, 0.5))),
        times_s=np.asarray(result.sample_times_s, float),
        patient_xy=places(result.patient),
        others_xy=np.array([places(i) for i in others]).reshape(len(others), len(tracks[0].at), 2),
        scale_px=scale,
    )


def sample_frames(
    path: str | Path,
    info: video.MediaInfo,
    vparams: video.VideoParams,
    max_side: int | None,
    samples: int,
) -> list[tuple[float, np.ndarray, float]]:
    """``samples`` frames spread over the clip: (time s, rgb (H, W, 3) uint8 at most
    ``max_side`` px long, scale = its size / the recording's). Each is decoded by seeking."""
    total = max(video.expected_frame_count(info, vparams), 1)
    k = max(1, min(samples, total))
    out = []
    for i in sorted({min(total - 1, int((j + 0.5) * total / k)) for j in range(k)}):
        for f in decode.iter_frames(
            path, info, vparams, start_index=i, stop_index=i + 1, max_side=max_side
        ):
            out.append((f.time_s, f.rgb, f.scale))
    return out


def find_people(
    path: str | Path,
    info: video.MediaInfo,
    vparams: video.VideoParams,
    max_side: int | None,
    samples: int,
    calibration: Calibration,
    person: int | None = None,
    person_at: tuple[float, float] | None = None,
) -> PeopleResult | None:
    """Everyone on the sampled frames and the patient (``people.find_people``), using the box
    outline the calibration located, if any. None when the frames cannot be read (the pose pass
    then runs on whole frames and reports a broken file with its own reason)."""
    try:
        frames = sample_frames(path, info, vparams, max_side, samples)
    except Exception as exc:
        log.warning("people: sampled frames unreadable (%s)", type(exc).__name__)
        return None
    box = calibration.details.get("box_corners_px") or []
    box_px = None
    if len(box) == 4:
        size = calibration.details.get("image_size") or [info.width, info.height]
        box_px = np.asarray(box, float) * [info.width / size[0], info.height / size[1]]
    return people.find_people(frames, (info.width, info.height), box_px, person, person_at)


PEOPLE_CHECK = "Check the choice on the recording page."
CLEAR_MARGIN = 0.25  # as people_files.CLEAR_MARGIN
_CUE_WORDS = {"frontal": ", mostly for facing the camera", "central": ", mostly for being "
              "central", "size": ", mostly for being larger in view"}  # fmt: skip


def people_warnings(found: PeopleResult, pose: PoseSequence) -> list[str]:
    """What the therapist should know about who was measured (issue 10, bad input)."""
    n, out = len(found.tracks), []
    if n == 0:
        out.append(
            "Nobody was found on the sampled frames; the whole frame was analysed. Film the "
            "patient from the front, upper body and both hands in view."
        )
    elif found.rule == "only_person":
        out.append(f"One person in view, taken as the patient. {PEOPLE_CHECK}")
    elif found.rule == "frontal_central_largest":
        cue = _CUE_WORDS.get(found.decided_by, "")
        why = (f"ahead on only {found.wins:.0%} of the sampled frames" if found.wins < 0.999
               else "only a little ahead of the next person")  # fmt: skip
        clear = "a clear choice" if found.margin >= CLEAR_MARGIN else f"not a clear choice: {why}"
        out.append(
            f"{n} people in view and the BBT box was not located: the patient was taken as the "
            f"most frontal, central and largest person{cue} ({clear}). {PEOPLE_CHECK}"
        )
    elif found.rule == "behind_box" and found.margin < CLEAR_MARGIN:
        out.append(f"{n} people near the box; the patient is not a clear choice. {PEOPLE_CHECK}")
    fps = 1.0 / float(np.median(np.diff(pose.times_s))) if len(pose) > 1 else 1.0
    gone = np.array([x in ("no person detected", AWAY) for x in pose.notes], dtype=bool)
    runs = _runs(gone, min_len=round(fps))
    if runs:
        secs = sum(b - a for a, b in runs) / fps
        out.append(
            f"The patient was out of view or not found for {secs:.1f} s ({len(runs)} "
            f"{'time' if len(runs) == 1 else 'times'}); those frames are excluded."
        )
    return out


def _runs(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """[start, end) of the runs of True at least ``min_len`` long."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
            if b - a >= max(min_len, 1)]  # fmt: skip
