"""Faces blurred (worker.pipeline.faces): real detectors on real frames, before and after.

The frames are from ../shared/media/upper_body_thumbs_up_720p.mp4 (one woman facing the camera;
her face was boxed by hand at FACE). A face counts as found when a detector's box has its centre
inside FACE: OpenCV's Haar frontal-face cascade (haarcascade_frontalface_default, the one the
issue names, at OpenCV's own threshold) or MediaPipe's full-range face detector (score >= 0.3).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from worker.pipeline import faces

FACE = (455, 160, 765, 510)  # x0, y0, x1, y1 in the clip's 1280×720 pixels, drawn by hand
SHOULDERS = ((887.0, 661.0), (362.0, 645.0))  # where the pose stage puts them on this clip


def frame(media_dir: Path, index: int) -> np.ndarray:
    import av

    with av.open(str(media_dir / "upper_body_thumbs_up_720p.mp4")) as c:
        for i, f in enumerate(c.decode(video=0)):
            if i == index:
                return np.ascontiguousarray(f.to_ndarray(format="rgb24"))
    raise AssertionError(f"no frame {index}")


def first_frames(media_dir: Path, n: int) -> list[np.ndarray]:
    """The clip's first ``n`` frames, (720, 1280, 3) RGB uint8."""
    import av

    with av.open(str(media_dir / "upper_body_thumbs_up_720p.mp4")) as c:
        return [f.to_ndarray(format="rgb24") for _, f in zip(range(n), c.decode(video=0),
                                                             strict=False)]  # fmt: skip


def haar_default(rgb: np.ndarray) -> list[faces.Box]:
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    rects = cascade.detectMultiScale(grey, 1.1, 3, minSize=(40, 40))
    return [(x, y, x + w, y + h) for x, y, w, h in np.asarray(rects).reshape(-1, 4)]


def inside(boxes: list[faces.Box], area: faces.Box) -> list[faces.Box]:
    x0, y0, x1, y1 = area
    return [b for b in boxes if x0 <= (b[0] + b[2]) / 2 <= x1 and y0 <= (b[1] + b[3]) / 2 <= y1]


def found(rgb: np.ndarray, area: faces.Box = FACE) -> dict[str, int]:
    return {
        "mediapipe": len(inside(faces.detect_mediapipe(rgb, 0.3), area)),
        "haar": len(inside(haar_default(rgb), area)),
    }


def detail(rgb: np.ndarray, area: faces.Box, where: np.ndarray | None = None) -> float:
    """Fraction of pixels inside ``area`` on a sharp edge (|Laplacian| >= 6 grey levels): the
    fine texture a face's features are made of (a smooth gradient's rounding gives <= 2).
    ``where``: (H, W) bool, the pixels to count (all when None)."""
    x0, y0, x1, y1 = (round(v) for v in area)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    edges = (np.abs(cv2.Laplacian(grey, cv2.CV_32F)) >= 6)[y0:y1, x0:x1]
    keep = where[y0:y1, x0:x1] if where is not None else np.ones_like(edges)
    return float(edges[keep].mean())


@pytest.mark.parametrize("index", [0, 96])
def test_frontal_face_found_raw_and_not_after_blurring(media_dir: Path, index: int) -> None:
    rgb = frame(media_dir, index)
    assert min(found(rgb).values()) >= 1  # both detectors do see her face
    out, regions = faces.blur_faces(rgb)
    assert regions and out.shape == rgb.shape and out.dtype == np.uint8
    assert found(out) == {"mediapipe": 0, "haar": 0}
    assert faces.detect_mediapipe(out, 0.1) == []  # nothing anywhere, even at a low score
    assert detail(out, FACE) < 0.1 * detail(rgb, FACE)
    # generous: the whole hand-drawn face box lies inside what was blurred
    assert any(r[0] <= FACE[0] and r[1] <= FACE[1] and r[2] >= FACE[2] and r[3] >= FACE[3]
               for r in regions)  # fmt: skip


def test_turned_face_is_blurred(media_dir: Path) -> None:
    """The head tilted 30° (the picture turned about the face): still found and blurred."""
    rgb = frame(media_dir, 0)
    c = ((FACE[0] + FACE[2]) / 2, (FACE[1] + FACE[3]) / 2)
    turned = cv2.warpAffine(rgb, cv2.getRotationMatrix2D(c, 30, 1.0), (1280, 720))
    inner = (c[0] - 120, c[1] - 120, c[0] + 120, c[1] + 120)
    assert found(turned, inner)["mediapipe"] >= 1
    out, _ = faces.blur_faces(turned)
    assert found(out, inner) == {"mediapipe": 0, "haar": 0}
    assert detail(out, inner) < 0.1 * detail(turned, inner)


def test_half_hidden_face_is_blurred_through_the_head_box(media_dir: Path) -> None:
    """A board over half the face: the detectors miss what is left of it, the head box from
    the shoulders does not."""
    rgb = frame(media_dir, 96).copy()
    rgb[FACE[1] : FACE[3], 610 : FACE[2] + 5] = 128  # the right half hidden
    left = (FACE[0], FACE[1], 610, FACE[3])  # the half still in view
    assert faces.detect_mediapipe(rgb, 0.3) == []  # the detectors alone would miss it
    head = faces.head_box(np.array([*SHOULDERS, *[(np.nan, np.nan)] * 6]))
    assert head is not None
    out, _ = faces.blur_faces(rgb, [head])
    assert detail(out, left) < 0.1 * detail(rgb, left)
    assert found(out) == {"mediapipe": 0, "haar": 0}


def test_head_box_geometry() -> None:
    nan = (np.nan, np.nan)
    facing = np.array([(100, 200), (200, 200), *[nan] * 6], float)
    assert faces.head_box(facing) == pytest.approx((90, 90, 210, 210))  # 1.2 s, 0.5 s above
    assert faces.head_box(facing, scale=0.5) == pytest.approx((45, 45, 105, 105))
    # turned sideways: narrow shoulders, the torso sets the size (0.6 × 200 px)
    sideways = np.array([(140, 200), (160, 200), *[nan] * 4, (150, 400), (150, 400)], float)
    assert faces.head_box(sideways) == pytest.approx((78, 68, 222, 212))
    # leaning: the box goes up along the hips-to-shoulders direction, not image up
    leaning = np.array([(100, 200), (200, 200), *[nan] * 4, (50, 250), (50, 250)], float)
    box = faces.head_box(leaning)
    assert box is not None and (box[0] + box[2]) / 2 > 150 + 40  # towards where it leans
    assert faces.head_box(np.array([(100, 200), nan, *[nan] * 6], float)) is None


def test_blurring_off_leaves_the_picture(media_dir: Path) -> None:
    rgb = frame(media_dir, 0)
    out, regions = faces.blur_faces(rgb, params=faces.FaceBlurParams(enabled=False))
    assert regions == [] and np.array_equal(out, rgb)


def test_stored_picture_blurred_in_place_once(media_dir: Path, tmp_path: Path) -> None:
    path = tmp_path / "frame_00001.png"
    cv2.imwrite(str(path), cv2.cvtColor(frame(media_dir, 0), cv2.COLOR_RGB2BGR))
    assert faces.ensure_blurred(path) >= 1
    stored = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert found(stored) == {"mediapipe": 0, "haar": 0}
    mtime = path.stat().st_mtime_ns
    assert faces.ensure_blurred(path) == 0 and path.stat().st_mtime_ns == mtime  # once only
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name, path.name + ".faces-blurred"]
