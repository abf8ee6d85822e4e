"""``bbt synth``: write SYNTHETIC analysis folders (same format as ``bbt analyze``) + a manifest.

    bbt synth --subjects 12 --condition healthy --seed 1 --out var/synth/healthy
    bbt synth --subjects 3 --condition trunk_compensation --severity 0.8 --seed 2 --out DIR
    bbt synth --list-conditions

Different seeds make different subjects (subject ids "synth-<seed>-<n>"). The manifest
(DIR/manifest.csv) lists folder, subject_id, condition, severity, synthetic and can be given
to ``bbt reference build --manifest`` (healthy sets only).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="generate synthetic BBT recordings (healthy or impaired)")
    p.add_argument("--subjects", type=int, default=1, help="how many subjects (default 1)")
    p.add_argument("--condition", default="healthy", help="healthy or an impaired condition")
    p.add_argument("--severity", type=float, default=0.5, help="0 = healthy .. 1 = marked")
    p.add_argument("--seed", type=int, default=0, help="different seeds = different subjects")
    p.add_argument("--seconds", type=float, default=60.0, help="seconds per recording (60)")
    p.add_argument("--hand", choices=("left", "right"), default=None,
                   help="force the tested hand (default: each subject's own)")  # fmt: skip
    p.add_argument("--no-plot", action="store_true", help="skip angles.png (faster)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--list-conditions", action="store_true", help="name the conditions, exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from worker.pipeline import synth

    if args.list_conditions:
        for name, cond in synth.CONDITIONS.items():
            print(f"{name:<26} {cond.description}")
        return 0
    if args.out is None:
        raise ValueError("--out is required (or --list-conditions)")
    if args.condition != synth.HEALTHY and args.condition not in synth.CONDITIONS:
        raise ValueError(f"unknown condition {args.condition!r}; see bbt synth --list-conditions")
    manifest = synth.write_synthetic_set(
        args.out,
        subjects=args.subjects,
        condition=args.condition,
        severity=args.severity,
        seed=args.seed,
        duration_s=args.seconds,
        plot=not args.no_plot,
        hand=args.hand,
    )
    print(f"wrote {args.subjects} SYNTHETIC recording(s) and {manifest}")
    return 0
