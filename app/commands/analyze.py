"""``bbt analyze VIDEO --hand left|right [--pitch DEG] [--out DIR]``; ``--person N`` or
``--person-at X,Y`` chooses the patient among the people found."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from app.config import get_settings


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="video -> world-aligned joint angles")
    p.add_argument("video", type=Path)
    p.add_argument("--hand", required=True, choices=("left", "right"), help="the hand tested")
    p.add_argument("--pitch", type=float, default=None, help="camera pitch in degrees (down +)")
    p.add_argument("--roll", type=float, default=0.0, help="camera roll in degrees")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: VIDEO.bbt/)")
    p.add_argument("--backend", default=None, help="pose backend (default: settings)")
    p.add_argument("--workers", type=int, default=None, help="1 = no decode-ahead thread")
    who = p.add_mutually_exclusive_group()
    who.add_argument(
        "--person",
        type=int,
        default=None,
        metavar="N",
        help="the patient is person N of people.json (default: chosen automatically)",
    )
    who.add_argument(
        "--person-at",
        type=point,
        default=None,
        metavar="X,Y",
        help="the patient is the person at this point (recording pixels)",
    )
    p.set_defaults(func=run)


def point(text: str) -> tuple[float, float]:
    """Parse ``X,Y`` into (x, y) pixels."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in pixels, got {text!r}") from None
    return x, y


def run(args: argparse.Namespace) -> int:
    """--pitch wins; otherwise the automatic calibration (the box, then a printed marker),
    uncalibrated if that fails. As in the web app, a low-confidence result is applied and
    flagged (summary.json warns; calibrate by hand with ``bbt calibrate --method corners``).
    """
    from tqdm import tqdm

    from worker.pipeline.analyze_file import analyze_file
    from worker.pipeline.camera import Calibration

    out = args.out or args.video.with_suffix(".bbt")
    given = None
    if args.pitch is not None:
        given = Calibration(args.pitch, args.roll, method="given", confidence=1.0)
    bar = tqdm(total=100, desc="analysing", unit="%", file=sys.stderr, leave=True,
               bar_format="{desc:<18} {bar} {n_fmt}% [{elapsed}<{remaining}]")  # fmt: skip

    def progress(stage: str, frac: float) -> None:
        bar.set_description_str(stage)
        bar.n = round(frac * 100)
        bar.refresh()

    try:
        params = get_settings().analysis_params(args.backend, args.workers)
        if args.person is not None or args.person_at is not None:
            params = replace(params, person=args.person, person_at=args.person_at)
        result = analyze_file(args.video, args.hand, out, params, given=given, progress=progress)
    finally:
        bar.close()
    auto_error = result.calibration.details.get("auto_error")
    if auto_error:
        print(f"warning: automatic calibration failed: {auto_error}", file=sys.stderr)
    if result.people is not None:
        chosen = result.people.patient
        print(f"people: {len(result.people.tracks)} found; patient = person {chosen} "
              f"({result.people.rule}, margin {result.people.margin:.2f})")  # fmt: skip
    valid = int(result.angles.valid.sum())
    print(f"wrote {out}  ({valid}/{len(result.angles.valid)} frames tracked)")
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0
