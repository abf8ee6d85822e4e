"""Error vs confidence of the automatic box calibration, and the trust threshold it supports.

Renders labelled scenes of ``scenes.WIDE`` (synthetic: known pitch, roll and box mask; wooden
tables, other woods, clutter, shadows, partial views, lens distortion), runs the ``auto``
method on a few frames of each, and prints, per confidence band, how many scenes fall there and
their |pitch error|. The threshold is chosen on the TUNING seeds only: the lowest confidence at
which the results that pass every other trust rule have a 95th-percentile error <= 3°, plus one
step of margin (the trusted sample is small). The
HELD-OUT seeds (never used to choose anything) are then reported with that threshold:
coverage (trusted / all), median and max |pitch error| and box-mask IoU among the trusted.

Each scene also falls in one failure bucket (``bucket``), printed per set and split by table
(a wooden table — one inside the wood-colour segmenter's band — or another): no box found,
bad mask (the voted segmentation's IoU with the true mask < 0.85; the default segmenter, with
its learned-mask fallback), fit wrong (|pitch error| > 3° on a good mask), right but untrusted,
trusted (and trusted but wrong). ``--tune-from`` / ``--tune`` pick the tuning seeds ``tune-from``
to ``tune`` - 1 (0-599 have been used; never 100000+), so a long tuning set can run as two
processes. ``--spread-all`` measures the per-frame spread of every scene under the threshold,
not only the borderline ones (every frame fitted, no early stop), so that the jsonl rows
(written as each scene is measured) can re-score other rules offline; the job's own edge-fit
restarts (``restarts``, low confidence only) are in the rows too (``restart_spread``; the job
stops them at the first that settles more than ``RESTART_MAX_DEG`` away, so a spread above it
is a lower bound, and every scene runs two, ``automatic.RESTART_COUNT``: rows dumped before
that, /tmp/calib/*.jsonl of 2026-12-15, ran all four).
``--restart-all`` runs the four restarts (no early stop, ``all_restarts``) on every scene under
the threshold that passes the other rules, the spread-trusted ones too (``restart_all``,
``restart_all_pitches``); ``--confident`` points both (``--spread-all``, ``--restart-all``) at
the confident scenes (at least ``AUTO_TRUST_CONFIDENCE``, passing the other rules) instead,
which the job trusts on confidence alone; ``--seeds`` measures the listed tuning seeds instead
of a range.

    .venv/bin/python bench/bench_calibration_trust.py [--tune 80] [--held-out 40] [--frames 6]
        [--held-out-start 100000] [--no-edges] [--jsonl rows.jsonl] [--spread-all]
        [--restart-all] [--confident] [--seeds 74,76,81]

``--held-out-start`` picks another held-out block (seeds 100000-100199 have been looked at
several times, by several sessions; 100200-100279 once, with ``automatic.support_ramp``;
100280-100359 once, with the spread measured by the job, on 2026-12-15; 100360-100439 once,
with the edge-fit restarts (``restarts``), on 2026-12-15; 100440-100519 once, with two restarts
for a borderline estimate, on 2026-12-15; 100520-100599 once, with two restarts for every
estimate (``automatic.RESTART_COUNT``), on 2026-12-15; 100600-100679 once, the rule unchanged,
on 2026-12-15; 100680-100759 and 100760-100839 once each, with the two restarts checking the
confident estimates too (``automatic.CONFIDENT_RESTART_MAX_DEG``), on 2026-12-15; 100840-100919
once, skipping restarts that start far from the estimate (``restarts.RESTART_MAX_START_DEG``),
on 2026-12-15; 100920 on are fresh);
``--no-edges`` switches the box fit's edge refinement off (the silhouette fit alone, as before
``boxedges``).

Rules re-scored on tuning seeds 0-799 and not kept (2026-12-15; rows of the 164 low-confidence
scenes left untrusted, ``--seeds ... --spread-all --restart-all``, and of the 31 confident ones
the check refuses, ``--confident --spread-all``; no held-out seed; 557 of 800 trusted before):
``RESTART_MAX_SHIFT_DEG`` 4° lets in a 6.5° fit (one restart run, 0.12° away), 8° 21 right and 5
over 3°; ``RESTART_MIN_CONFIDENCE`` 0 (restarts within 0.3°) 7 right and a 24.5° fit; the spread
below ``SPREAD_BAND`` (<= 1.5°) a 5.1° fit. Cleanest: spread <= 2.0° and restarts <= 1.0° at any
confidence, and a refused confident one kept at spread <= 1.5°: +13 (71.2 %), none over 2°, but a
4.0° and a 3.1° fit only 0.2° past those limits; too few to spend a held-out block on.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from worker.pipeline.calibration import CalibrationParams, calibrate_frames
from worker.pipeline.calibration.automatic import (
    AUTO_TRUST_CONFIDENCE,
    BOX_MAX_SPREAD_DEG,
    CONFIDENT_RESTART_MAX_DEG,
    box_trust,
    needs_spread,
)
from worker.pipeline.calibration.box import BoxPose
from worker.pipeline.calibration.boxedges import EdgeFitParams
from worker.pipeline.calibration.boxfit import BoxFitParams, render_silhouette
from worker.pipeline.calibration.frames import still_image
from worker.pipeline.calibration.masks import (
    ConsensusParams,
    agreement_weight,
    consensus,
    create_segmenter,
    iou,
    mask_agreement,
)
from worker.pipeline.calibration.restarts import pose_of, restart_pitches, restart_spread
from worker.pipeline.calibration.scenes import WIDE, Scene, render_scene
from worker.pipeline.calibration.spread import frame_pitch_spread
from worker.pipeline.calibration.wood import WoodColorParams, in_wood_band
from worker.pipeline.errors import CalibrationError

HELD_OUT_BASE = 100_000  # held-out seeds start here; tuning seeds are 0..N-1
BANDS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.01)
THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
BAD_MASK_IOU = 0.85  # a voted mask below this IoU with the truth is a segmentation failure
WRONG_DEG = 3.0  # |pitch error| above this on a good mask is a fit failure
BUCKETS = ("trusted", "trusted but wrong", "right, untrusted", "fit wrong", "bad mask",
           "no box found")  # fmt: skip


def segmentation_iou(scene: Scene) -> float:
    """IoU of the default segmenter's voted box mask with the true one (0: none voted)."""
    seg = create_segmenter("wood_color")
    try:
        con = consensus([seg.segment(f) for f in scene.frames], ConsensusParams())
    except CalibrationError:
        return 0.0
    return iou(con.box, scene.mask > 0)


def _job_masks(scene: Scene) -> tuple[list[np.ndarray], Any, tuple[int, int]]:
    """The colour masks at the job's working resolution, their consensus, and the frame (W, H),
    as ``methods.auto_calibration`` makes them."""
    h, w = scene.frames[0].shape[:2]
    scale = min(1.0, 480 / max(h, w))  # CalibrationParams.consensus_px
    small = (max(1, round(w * scale)), max(1, round(h * scale)))
    seg = create_segmenter("wood_color")
    masks = [cv2.resize(seg.segment(f), small, interpolation=cv2.INTER_NEAREST)
             for f in scene.frames]  # fmt: skip
    return masks, consensus(masks, ConsensusParams()), (w, h)


def borderline_spread(scene: Scene, full: bool = False) -> tuple[float, list[float], float]:
    """The per-frame pitch spread as ``methods.auto_calibration`` measures it (same masks at
    its working resolution, same kept frames): (degrees, the pitches, seconds of the fits);
    ``full``: fit every frame (no early stop above the limit), for re-scoring offline."""
    masks, con, (w, h) = _job_masks(scene)
    t0 = time.perf_counter()
    stop = None if full else BOX_MAX_SPREAD_DEG
    spread, pitches = frame_pitch_spread(masks, con.kept, (w, h), stop_above_deg=stop)
    return spread, pitches, time.perf_counter() - t0


def all_restarts(scene: Scene, details: dict[str, Any]) -> tuple[float, list[float], float]:
    """The edge-fit restarts as ``restarts.edge_restarts`` runs them (same voted mask, per-pixel
    weight and still image, the box method's default fit settings) but all four, whatever they
    give: (spread degrees, the pitches, seconds of the refinements)."""
    masks, con, (w, h) = _job_masks(scene)
    weight = agreement_weight(mask_agreement(masks, con), CalibrationParams().agreement_full,
                              (w, h))  # fmt: skip
    still = still_image([scene.frames[i] for i in np.flatnonzero(con.kept)], 640)
    box_mask = cv2.resize(con.mask, (w, h), interpolation=cv2.INTER_NEAREST) > 0
    start, refined = (pose_of(details[k], (w, h)) for k in ("silhouette_pose", "box_pose"))
    t0 = time.perf_counter()
    pitches = restart_pitches(still, box_mask, start, refined, EdgeFitParams(), BoxFitParams(),
                              weight, stop_past_deg=None)  # fmt: skip
    return restart_spread(refined.pitch_deg, pitches), pitches, time.perf_counter() - t0


def bucket(row: dict[str, Any], threshold: float) -> str:
    """The one failure bucket of a measured scene (``BUCKETS``)."""
    if "failed" in row:
        return "no box found"
    if row["other_rules_ok"] and row["confidence"] >= threshold:
        return "trusted" if row["err"] <= WRONG_DEG else "trusted but wrong"
    if row["seg_iou"] < BAD_MASK_IOU:
        return "bad mask"
    return "fit wrong" if row["err"] > WRONG_DEG else "right, untrusted"


def measure(
    seed: int,
    n_frames: int,
    params: CalibrationParams | None = None,
    spread_all: bool = False,
    restart_all: bool = False,
    confident: bool = False,
) -> dict[str, Any]:
    """One scene's row; ``spread_all``: the per-frame spread of every untrusted-by-confidence
    scene (for re-scoring other rules offline), not only of borderline ones; ``restart_all``:
    all four edge-fit restarts of every one of them (``all_restarts``); ``confident``: both of
    the confident ones (at least ``AUTO_TRUST_CONFIDENCE``) instead."""
    scene = render_scene(seed, WIDE, n_frames=n_frames)
    truth_p, truth_r = scene.camera.pitch_deg, scene.camera.roll_deg
    row: dict[str, Any] = {"seed": seed, "pitch": truth_p, "roll": truth_r,
                           "wooden_table": in_wood_band(scene.table_rgb, WoodColorParams()),
                           "seg_iou": segmentation_iou(scene)}  # fmt: skip
    t0 = time.perf_counter()
    try:
        cal = calibrate_frames(list(enumerate(scene.frames)), "auto", params)
    except CalibrationError as exc:
        return row | {"failed": exc.reason, "seconds": time.perf_counter() - t0}
    d = cal.details
    pose = d.get("box_pose")
    iou = float("nan")
    if pose:
        w, h = scene.camera.size
        p = [float(v) for v in pose]
        sil = render_silhouette(BoxPose(p[0], p[1], p[2], p[3], p[4], p[5], p[6], (w, h)), 1) > 0.5
        gt = scene.mask > 0
        iou = float((sil & gt).sum() / max((sil | gt).sum(), 1))
    assert cal.pitch_deg is not None
    others = box_trust(1.0, d["frames_kept"], d["frames_used"], cal.pitch_deg, cal.roll_deg)
    spread: dict[str, Any] = {}
    chosen = (cal.confidence >= AUTO_TRUST_CONFIDENCE) == confident  # the scenes measured
    if not others and (needs_spread(cal.confidence) or (spread_all and chosen)):
        deg, pitches, secs = borderline_spread(scene, spread_all)
        spread = {"spread": deg, "frame_pitches": pitches, "spread_s": secs}
    if not others and restart_all and chosen and "silhouette_pose" in d:
        deg, pitches, secs = all_restarts(scene, d)
        spread |= {"restart_all": deg, "restart_all_pitches": pitches, "restart_all_s": secs}
    rule = box_trust(cal.confidence, d["frames_kept"], d["frames_used"], cal.pitch_deg,
                     cal.roll_deg, spread.get("spread"), d.get("restart_spread_deg"))  # fmt: skip
    return (
        row
        | spread
        | {
            "trusted": not rule,
            "job_trusted": cal.trusted,  # the job's own verdict (the same, unless rows re-score)
            "est_pitch": cal.pitch_deg,
            "est_roll": cal.roll_deg,
            "err": abs(cal.pitch_deg - truth_p),
            "roll_err": abs(cal.roll_deg - truth_r),
            "confidence": cal.confidence,
            "tolerance": d.get("pitch_tolerance_deg"),
            "fit_iou": d.get("fit_iou"),
            "cut": d.get("box_cut_by_frame"),
            "kept": d.get("frames_kept"),
            "learned_mask": d.get("colour_prior_took_table"),
            "focal": None if not pose else pose[6],
            "yaw": d.get("yaw_deg"),
            "area": d.get("box_area_frac"),
            "best_frame_iou": d.get("best_frame_iou"),
            "silhouette_pitch": d.get("silhouette_pitch_deg"),
            "edge_support": d.get("edge_support"),
            "edge_inner_support": d.get("edge_inner_support"),
            "edge_chamfer_px": d.get("edge_chamfer_px"),
            "kept_iou_min": d.get("kept_frame_iou_min"),
            "mask_agreement": d.get("mask_agreement"),
            "fit_pitch": d.get("fit_pitch_deg"),
            "restart_spread": d.get("restart_spread_deg"),
            "restart_pitches": d.get("restart_pitches_deg"),
            "other_rules_ok": not others,
            "iou": iou,
            "seconds": time.perf_counter() - t0,
        }
    )


def band_table(rows: list[dict[str, Any]], title: str) -> None:
    print(f"\n{title}: {len(rows)} scenes, {sum('failed' in r for r in rows)} with no box found")
    print(f"{'confidence':>12} {'n':>4} {'n ok*':>6} {'median|e|':>10} {'p95|e|':>8} {'max|e|':>8}")
    for lo, hi in itertools.pairwise(BANDS):
        sel = [r for r in rows if "err" in r and lo <= r["confidence"] < hi]
        ok = [r["err"] for r in sel if r["other_rules_ok"]]
        errs = np.array([r["err"] for r in sel])
        if len(errs) == 0:
            print(f"{lo:5.2f}-{min(hi, 1):4.2f} {0:>6}")
            continue
        p95 = np.percentile(errs, 95)
        print(f"{lo:5.2f}-{min(hi, 1):4.2f} {len(errs):>6} {len(ok):>6} {np.median(errs):>10.2f} "
              f"{p95:>8.2f} {errs.max():>8.2f}")  # fmt: skip
    print("  (* ok = also passes the other trust rules: frames kept, plausible pitch/roll)")


def trusted_stats(rows: list[dict[str, Any]], threshold: float) -> dict[str, float]:
    tr = [r for r in rows if "err" in r and r["other_rules_ok"] and r["confidence"] >= threshold]
    errs = np.array([r["err"] for r in tr]) if tr else np.array([np.nan])
    ious = np.array([r["iou"] for r in tr]) if tr else np.array([np.nan])
    return {
        "threshold": threshold,
        "trusted": len(tr),
        "coverage": len(tr) / max(len(rows), 1),
        "median_err": float(np.median(errs)),
        "p95_err": float(np.percentile(errs, 95)),
        "max_err": float(errs.max()),
        "miou": float(np.nanmean(ious)),
    }


def bucket_table(rows: list[dict[str, Any]], title: str) -> None:
    print(f"\n{title}: failure buckets at AUTO_TRUST_CONFIDENCE = {AUTO_TRUST_CONFIDENCE}")
    print(f"{'bucket':>18} {'all':>5} {'wooden':>7} {'other':>6}")
    for name in BUCKETS:
        sel = [r for r in rows if bucket(r, AUTO_TRUST_CONFIDENCE) == name]
        wood = sum(r["wooden_table"] for r in sel)
        print(f"{name:>18} {len(sel):>5} {wood:>7} {len(sel) - wood:>6}")
    wood = sum(r["wooden_table"] for r in rows)
    print(f"{'(scenes)':>18} {len(rows):>5} {wood:>7} {len(rows) - wood:>6}")


def shipped_table(rows: list[dict[str, Any]], title: str) -> None:
    """The shipped rule (``trusted``: confidence, or a steady per-frame spread when borderline)
    by table type: coverage, median / p95 / max |pitch error| and box mIoU of the trusted."""
    print(f"\n{title}: as shipped (box_trust with the per-frame spread), by table")
    print(f"{'table':>8} {'trusted':>9} {'cover':>6} {'median':>7} {'p95':>6} {'max':>6} "
          f"{'mIoU':>6} {'promoted':>9}")  # fmt: skip
    for name, sel in (("all", rows), ("wooden", [r for r in rows if r["wooden_table"]]),
                      ("other", [r for r in rows if not r["wooden_table"]])):  # fmt: skip
        tr = [r for r in sel if r.get("trusted")]
        e = np.array([r["err"] for r in tr] or [np.nan])
        m = np.array([r["iou"] for r in tr] or [np.nan])
        up = sum(r["confidence"] < AUTO_TRUST_CONFIDENCE for r in tr)
        print(f"{name:>8} {len(tr):>4}/{len(sel):<4} {len(tr) / max(len(sel), 1):>6.0%} "
              f"{np.median(e):>7.2f} {np.percentile(e, 95):>6.2f} {e.max():>6.2f} "
              f"{m.mean():>6.3f} {up:>9}")  # fmt: skip
    restarted = [r for r in rows if r.get("restart_spread") is not None]
    rest = [r for r in restarted if r["confidence"] < AUTO_TRUST_CONFIDENCE]
    if rest:
        ok = [r for r in rest if r["trusted"] and r["confidence"] < AUTO_TRUST_CONFIDENCE]
        e = np.array([r["err"] for r in ok] or [np.nan])
        print(
            f"  low-confidence scenes whose edge fit was restarted: {len(rest)}; trusted on it "
            f"(or the spread) {len(ok)}, |e| median {np.median(e):.2f}°, max {e.max():.2f}°"
        )
    sure = [r for r in restarted if r["confidence"] >= AUTO_TRUST_CONFIDENCE]
    if sure:
        out = [r for r in sure if not r["trusted"]]
        e = np.array([r["err"] for r in out] or [np.nan])
        print(f"  confident scenes restarted: {len(sure)}; refused on it (restarts over "
              f"{CONFIDENT_RESTART_MAX_DEG}°) {len(out)}, |e| of those median "
              f"{np.median(e):.2f}°, max {e.max():.2f}°, over {WRONG_DEG:.0f}°: "
              f"{int((e > WRONG_DEG).sum())}")  # fmt: skip
    bord = [r for r in rows if "spread" in r]
    if bord:
        secs = np.array([r["spread_s"] for r in bord])
        print(
            f"  borderline scenes fitted frame by frame: {len(bord)}, per-frame fits median "
            f"{np.median(secs):.2f} s, max {secs.max():.2f} s (4 frames 640x360)"
        )
        for r in sorted(bord, key=lambda r: r["spread"]):
            print(f"    seed {r['seed']:>6} conf {r['confidence']:.2f} spread {r['spread']:5.2f}° "
                  f"|e| {r['err']:5.2f}° trusted {r['trusted']}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tune", type=int, default=80)
    ap.add_argument("--tune-from", type=int, default=0, help="first tuning seed")
    ap.add_argument("--held-out", type=int, default=40)
    ap.add_argument("--held-out-start", type=int, default=HELD_OUT_BASE, help="first held-out seed")
    ap.add_argument("--no-edges", action="store_true", help="silhouette fit only (no boxedges)")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--jsonl", type=Path, default=None, help="also write every row here")
    ap.add_argument("--spread-all", action="store_true",
                    help="per-frame spread of all scenes under the threshold")  # fmt: skip
    ap.add_argument("--restart-all", action="store_true",
                    help="all four edge-fit restarts of scenes under the threshold")  # fmt: skip
    ap.add_argument("--confident", action="store_true",
                    help="--spread-all, --restart-all: the confident scenes instead")  # fmt: skip
    ap.add_argument("--seeds", default=None, help="comma-separated tuning seeds (not a range)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    params = CalibrationParams(point_map_options=(("edges", None),)) if args.no_edges else None
    start = args.held_out_start
    # each row is written as soon as it is measured: a long run stopped early keeps its rows
    fh = args.jsonl.open("w") if args.jsonl else None

    def run(name: str, seeds: range | list[int]) -> list[dict[str, Any]]:
        rows = []
        for s in seeds:
            row = measure(s, args.frames, params, args.spread_all, args.restart_all,
                          args.confident)  # fmt: skip
            rows.append(row)
            if fh:
                fh.write(json.dumps({"set": name, **rows[-1]}) + "\n")
                fh.flush()
        return rows

    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
    if seeds and max(seeds) >= HELD_OUT_BASE:
        raise SystemExit("--seeds takes tuning seeds only (under 100000)")
    tune = run("tune", seeds or range(args.tune_from, args.tune))
    held = run("held_out", range(start, start + args.held_out))
    if fh:
        fh.close()
    band_table(tune, "TUNING scenes (synthetic, scenes.WIDE seeds 0..)")
    print("\nthreshold  trusted coverage median|e| p95|e| max|e|  mIoU   (tuning)")
    chosen = None
    for t in THRESHOLDS:
        st = trusted_stats(tune, t)
        print(f"{t:9.2f} {st['trusted']:8d} {st['coverage']:8.0%} {st['median_err']:9.2f} "
              f"{st['p95_err']:6.2f} {st['max_err']:6.2f} {st['miou']:6.3f}")  # fmt: skip
        if chosen is None and st["trusted"] and st["p95_err"] <= 3.0:
            chosen = t
    margin = None if chosen is None else THRESHOLDS[min(THRESHOLDS.index(chosen) + 1, 8)]
    print(f"\nlowest threshold with p95 <= 3° on tuning: {chosen}; with one step of margin: "
          f"{margin} (shipped: AUTO_TRUST_CONFIDENCE = {AUTO_TRUST_CONFIDENCE})")  # fmt: skip
    bucket_table(tune, "TUNING")
    shipped_table(tune, "TUNING")
    band_table(held, f"HELD-OUT scenes (seeds {start}-{start + args.held_out - 1})")
    bucket_table(held, "HELD-OUT")
    shipped_table(held, "HELD-OUT")
    st = trusted_stats(held, AUTO_TRUST_CONFIDENCE)
    print(f"\nheld-out at {AUTO_TRUST_CONFIDENCE}: trusted {st['trusted']}/{len(held)} "
          f"({st['coverage']:.0%}), median |e| {st['median_err']:.2f}°, p95 {st['p95_err']:.2f}°, "
          f"max {st['max_err']:.2f}°, box mIoU {st['miou']:.3f}")  # fmt: skip
    secs = [r["seconds"] for r in tune + held]
    print(f"calibration per scene ({args.frames} frames 640x360): median {np.median(secs):.1f} s")


if __name__ == "__main__":
    main()
