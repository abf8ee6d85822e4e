"""``bbt reference build --manifest FILE --out REF`` and ``bbt reference show REF``.

The manifest is a CSV file with a header row; columns (extra columns are ignored):

    folder      an analysis folder written by ``bbt analyze`` or ``bbt synth``, relative to the
                manifest's own folder (or absolute)
    subject_id  the healthy subject (leave-subject-out groups recordings by it)
    condition   optional; only "healthy" rows (or an empty value) may go into a reference
    severity    optional, informational
    synthetic   optional 0/1; otherwise read from the folder's summary.json

``bbt synth`` writes such a manifest. The members' filter settings (summary.json, which must
agree) and movement-phase labels (movement.json, for per-phase scores) go into the reference.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from worker.pipeline.errors import ReferenceBuildError

if TYPE_CHECKING:
    import numpy as np

    from worker.pipeline.artifacts import AngleTable
    from worker.pipeline.filtering import FilterParams
    from worker.pipeline.reference import MemberRecording


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reference", help="build or inspect a healthy reference version")
    rsub = p.add_subparsers(dest="reference_command", required=True, metavar="ACTION")
    b = rsub.add_parser("build", help="build a reference from a manifest of healthy folders")
    b.add_argument("--manifest", required=True, type=Path, help="CSV: folder, subject_id, ...")
    b.add_argument("--out", required=True, type=Path, help="reference file to write (new)")
    b.add_argument("--version", default=None, help="version name (default: time + hash)")
    b.add_argument("--k", type=int, default=None, help="nearest healthy frames (default 15)")
    b.add_argument("--components", type=int, default=None, help="finger PCs (default 9)")
    b.add_argument("--umap-neighbors", type=int, default=None, help="UMAP n_neighbors (20)")
    b.add_argument("--umap-min-dist", type=float, default=None, help="UMAP min_dist (0.2)")
    b.add_argument("--seed", type=int, default=None, help="UMAP seed (0)")
    b.add_argument("--umap-max-frames", type=int, default=None,
                   help="fit UMAP on at most this many frames (40000; 0 = all)")  # fmt: skip
    b.set_defaults(func=run_build)
    s = rsub.add_parser("show", help="print a reference file's summary as JSON")
    s.add_argument("reference", type=Path)
    s.set_defaults(func=run_show)


def read_manifest(path: Path) -> list[tuple[MemberRecording, AngleTable]]:
    """Read a manifest and the angle tables it lists (see the module docstring)."""
    from worker.pipeline.artifacts import read_angles

    return [(member, read_angles(folder)) for member, folder in manifest_folders(path)]


def manifest_folders(path: Path) -> list[tuple[MemberRecording, Path]]:
    """Read a manifest: each healthy member and its analysis folder (checked to exist)."""
    from worker.pipeline.artifacts import SUMMARY_JSON, read_summary
    from worker.pipeline.reference import MemberRecording

    if not path.is_file():
        raise FileNotFoundError(f"No manifest at {path}.")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not {"folder", "subject_id"} <= set(rows[0]):
        raise ReferenceBuildError(
            f"{path.name} must be a CSV with at least the columns folder and subject_id."
        )
    out = []
    for n, row in enumerate(rows, start=2):
        folder = (path.parent / row["folder"].strip()).resolve()
        subject = (row.get("subject_id") or "").strip()
        condition = (row.get("condition") or "healthy").strip() or "healthy"
        if not subject:
            raise ReferenceBuildError(f"{path.name} line {n}: subject_id is empty.")
        if condition != "healthy":
            raise ReferenceBuildError(
                f"{path.name} line {n}: condition is {condition!r}; a reference is built from "
                "healthy recordings only."
            )
        if not folder.is_dir():
            raise ReferenceBuildError(f"{path.name} line {n}: no analysis folder at {folder}.")
        flag = (row.get("synthetic") or "").strip()
        if flag:
            synthetic = flag.lower() in ("1", "true", "yes")
        else:
            synthetic = (folder / SUMMARY_JSON).is_file() and bool(
                read_summary(folder).get("synthetic", False)
            )
        member = MemberRecording(subject_id=subject, recording_id=folder.name, synthetic=synthetic)
        out.append((member, folder))
    return out


def read_members(
    path: Path,
) -> tuple[list[tuple[MemberRecording, AngleTable]], FilterParams, list[np.ndarray | None]]:
    """A manifest's members with their angle tables, the filter settings they share (from
    their summary.json) and each one's movement-phase labels (from movement.json, None
    without it): what ``build_reference`` takes.

    Raises:
        ReferenceBuildError: a bad manifest, or members analysed with different settings.
    """
    from worker.pipeline.artifacts import SUMMARY_JSON, read_angles, read_summary
    from worker.pipeline.reference import common_filtering, read_phase_labels

    members, summaries, phases = [], [], []
    for member, folder in manifest_folders(path):
        table = read_angles(folder)
        members.append((member, table))
        summaries.append(read_summary(folder) if (folder / SUMMARY_JSON).is_file() else {})
        phases.append(read_phase_labels(folder, table.times_s))
    return members, common_filtering(summaries), phases


def run_build(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from worker.pipeline.reference import ReferenceParams, build_reference, save_reference

    if args.out.exists():
        raise ReferenceBuildError(f"{args.out} exists; reference versions are immutable.")
    members, filtering, phases = read_members(args.manifest)
    params = ReferenceParams()
    for field, value in (
        ("k", args.k),
        ("n_components", args.components),
        ("umap_neighbors", args.umap_neighbors),
        ("umap_min_dist", args.umap_min_dist),
        ("seed", args.seed),
        ("umap_max_frames", args.umap_max_frames),
    ):
        if value is not None:
            params = replace(params, **{field: value})  # fmt: skip

    def progress(stage: str, frac: float) -> None:
        if frac == 0.0:
            print(f"{stage}...", file=sys.stderr)

    ref = build_reference(
        members, params, progress, version=args.version, filtering=filtering, phases=phases
    )
    save_reference(ref, args.out)
    print(json.dumps({"written": str(args.out), **ref.summary()}, indent=2))
    return 0


def run_show(args: argparse.Namespace) -> int:
    from worker.pipeline.reference import load_reference

    print(json.dumps(load_reference(args.reference).summary(), indent=2))
    return 0
