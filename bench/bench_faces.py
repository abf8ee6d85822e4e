"""Face blurring: coverage (recall) on hand-annotated faces, tuned set vs held-out set; speed.

Every face box below was drawn by hand by looking at the picture (not taken from a detector).
A face counts as *covered* when >= 80 % of its box lies inside the blurred regions, and as
*found after* when MediaPipe (score >= 0.3) or a Haar frontal/profile cascade still fires
with its centre inside the box on the blurred picture. Each face is also tried turned (the
picture rotated ±30° about it) and half hidden (a grey board pasted over one half; the other
half must be blurred).

Tuned set: frames of ../shared/media clips (the settings in ``FaceBlurParams`` were chosen
looking at these). Held-out set: pictures from opencv-doc and frames of its Megamind.avi
(two people, a background face, a head turned away), never looked at while tuning.

    .venv/bin/python bench/bench_faces.py [--tuned-only]

Speed: ms per picture blurred, and the face-blurred copy of a 1080p clip in s per s of video.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("GLOG_minloglevel", "2")

from worker.pipeline import faces  # noqa: E402

MEDIA = Path(os.environ.get("BBT_MEDIA_DIR", ROOT.parent / "shared" / "media"))
DATA = Path("/usr/share/doc/opencv-doc/examples/data")
HTML = Path("/usr/share/doc/opencv-doc/opencv4/html")
Box = tuple[float, float, float, float]

# (source, frame index or None for a still, [hand-drawn face boxes x0, y0, x1, y1])
TUNED = [
    (MEDIA / "upper_body_thumbs_up_720p.mp4", i, [(455, 160, 765, 510)])
    for i in (0, 32, 64, 96, 128, 160, 192)
] + [
    (MEDIA / "seated_reach_grasp_cube_aruco.mp4", i, [(136, 14, 170, 54)]) for i in (27, 36)
]  # fmt: skip
HELD_OUT = [
    (DATA / "messi5.jpg", None, [(222, 88, 264, 132)]),
    (HTML / "facereg.jpg", None, [(10, 5, 75, 80), (115, 5, 185, 80), (15, 105, 90, 185),
                                  (115, 105, 185, 185)]),
    (HTML / "face_swapped.jpg", None, [(100, 60, 215, 215)]),
    (DATA / "Megamind.avi", 45, [(220, 165, 370, 320), (455, 175, 530, 265)]),
    (DATA / "Megamind.avi", 90, [(235, 155, 395, 320), (470, 160, 545, 260)]),
    (DATA / "Megamind.avi", 135, [(405, 140, 580, 370), (0, 170, 110, 330)]),
    (DATA / "Megamind.avi", 180, [(225, 140, 420, 345)]),
]  # fmt: skip


def load(source: Path, index: int | None) -> np.ndarray | None:
    """(H, W, 3) RGB uint8: a still, or frame ``index`` of a video (None when absent)."""
    if not source.is_file():
        return None
    if index is None:
        bgr = cv2.imread(str(source))
        return None if bgr is None else np.ascontiguousarray(bgr[..., ::-1])
    import av

    with av.open(str(source)) as c:
        for i, frame in enumerate(c.decode(video=0)):
            if i == index:
                return np.ascontiguousarray(frame.to_ndarray(format="rgb24"))
    return None


def variants(rgb: np.ndarray, box: Box) -> list[tuple[str, np.ndarray, Box]]:
    """The face as seen, turned ±30° in the picture, and half hidden by a board."""
    out = [("as seen", rgb, box)]
    x0, y0, x1, y1 = box
    c = ((x0 + x1) / 2, (y0 + y1) / 2)
    h, w = rgb.shape[:2]
    for deg in (30, -30):
        m = cv2.getRotationMatrix2D(c, deg, 1.0)
        rot = cv2.warpAffine(rgb, m, (w, h), borderMode=cv2.BORDER_REFLECT)
        # the face's own box turns with it; its inner part (0.8) stays a face box
        half = 0.4 * min(x1 - x0, y1 - y0)
        out.append((f"turned {deg:+d}°", rot, (c[0] - half, c[1] - half, c[0] + half, c[1] + half)))
    for side in ("left", "right"):
        img = rgb.copy()
        xm = round(c[0])
        if side == "left":
            img[round(y0) : round(y1), max(0, round(x0) - 5) : xm] = 128
            out.append(("half hidden (left)", img, (xm, y0, x1, y1)))
        else:
            img[round(y0) : round(y1), xm : round(x1) + 5] = 128
            out.append(("half hidden (right)", img, (x0, y0, xm, y1)))
    return out


def covered(box: Box, regions: list[Box], shape: tuple[int, ...]) -> float:
    """Fraction of ``box`` (clipped to the picture) inside the union of ``regions``."""
    h, w = shape[:2]
    mask = np.zeros((h, w), bool)
    for a, b, c, d in regions:
        mask[max(0, int(b)) : max(0, int(np.ceil(d))), max(0, int(a)) : max(0, int(np.ceil(c)))] = 1
    a, b = max(0, int(box[0])), max(0, int(box[1]))
    c, d = min(w, int(np.ceil(box[2]))), min(h, int(np.ceil(box[3])))
    return float(mask[b:d, a:c].mean()) if c > a and d > b else 1.0


def found_in(box: Box, rgb: np.ndarray) -> bool:
    """Whether a detector still fires with its centre inside ``box`` on ``rgb``."""
    dets = faces.detect_mediapipe(rgb, 0.3) + faces.detect_haar(rgb, 640, 3, 0.05, 1.1)
    x0, y0, x1, y1 = box
    return any(x0 <= (a + c) / 2 <= x1 and y0 <= (b + d) / 2 <= y1 for a, b, c, d in dets)


def evaluate(name: str, items: list, params: faces.FaceBlurParams) -> None:
    rows: dict[str, list[tuple[bool, bool, bool]]] = {}
    times = []
    for source, index, boxes in items:
        rgb = load(source, index)
        if rgb is None:
            print(f"  ({source.name} not found: skipped)")
            continue
        for box in boxes:
            for label, img, gt in variants(rgb, box):
                raw = found_in(gt, img)
                t = time.perf_counter()
                out, regions = faces.blur_faces(img, params=params)
                times.append(time.perf_counter() - t)
                rows.setdefault(label, []).append(
                    (covered(gt, regions, img.shape) >= 0.8, found_in(gt, out), raw)
                )
    print(f"\n{name}: faces covered (>= 80 % of the box blurred) / still found after blurring")
    total = [r for v in rows.values() for r in v]
    for label, v in [*rows.items(), ("all", total)]:
        cov = sum(r[0] for r in v)
        after = sum(r[1] for r in v)
        raw = sum(r[2] for r in v)
        print(f"  {label:22s} covered {cov:2d}/{len(v):2d} ({cov / len(v):4.0%})  found after "
              f"{after}/{len(v)}  (detectors found {raw}/{len(v)} before)")  # fmt: skip
    if times:
        print(f"  time per picture: median {1000 * np.median(times):.0f} ms")


def speed(seconds: float = 8.0) -> None:
    """ms per picture (an overlay-sized and a 1080p frame) and the face-blurred copy of a 1080p
    clip in s per s of video (the clip: the thumbs-up clip upscaled, as bench_analyze does)."""
    import tempfile

    from tests.clips import make_clip
    from worker.pipeline import video_blur

    src = MEDIA / "upper_body_thumbs_up_720p.mp4"
    if not src.is_file():
        print("\n(speed: media folder absent)")
        return
    import av

    with av.open(str(src)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    full = [cv2.resize(f, (1920, 1080)) for f in frames]
    print(f"\nspeed (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    for label, size in (("overlay 720×405", (720, 405)), ("calibration frame 1920×1080", None)):
        pics = [cv2.resize(f, size) if size else full[i] for i, f in enumerate(frames[::40])]
        faces.blur_faces(pics[0])  # models loaded
        t = time.perf_counter()
        for p in pics:
            faces.blur_faces(p)
        print(f"  blur_faces, {label}: {1000 * (time.perf_counter() - t) / len(pics):.0f} ms")
    n = round(seconds * 25)
    clip_frames = [full[i % len(full)] for i in range(n)]
    with tempfile.TemporaryDirectory() as tmp:
        clip = make_clip(Path(tmp) / "clip.mp4", fps=25, size=(1920, 1080), frames=clip_frames,
                         times_s=[i / 25 for i in range(n)])  # fmt: skip
        report = video_blur.blur_video(clip, Path(tmp) / "blurred.mp4")
    print(
        f"  blur_video, 1080p 25 fps, {seconds:.0f} s: {report.seconds:.1f} s = "
        f"{report.seconds / seconds:.2f} s per s of video ({report.as_dict()})"
    )


def main() -> None:
    params = faces.FaceBlurParams()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {params}")
    evaluate("TUNED (../shared/media frames)", TUNED, params)
    if "--tuned-only" in sys.argv:
        return
    evaluate("HELD-OUT (opencv-doc pictures, Megamind.avi)", HELD_OUT, params)
    speed()


if __name__ == "__main__":
    main()
