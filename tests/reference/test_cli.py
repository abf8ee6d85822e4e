"""CLI round trip: bbt synth -> bbt reference build -> bbt score (JSON)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from app.cli import main


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def synth_dirs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cli")
    dirs = {"healthy": root / "healthy", "impaired": root / "impaired", "test": root / "test"}
    assert main(["synth", "--subjects", "6", "--condition", "healthy", "--seed", "11",
                 "--seconds", "8", "--no-plot", "--out", str(dirs["healthy"])]) == 0  # fmt: skip
    assert main(["synth", "--subjects", "1", "--condition", "healthy", "--seed", "12",
                 "--seconds", "8", "--out", str(dirs["test"])]) == 0  # fmt: skip
    assert main(["synth", "--subjects", "1", "--condition", "trunk_compensation",
                 "--severity", "1", "--seed", "12", "--seconds", "8", "--no-plot",
                 "--out", str(dirs["impaired"])]) == 0  # fmt: skip
    return dirs


def _folder(d: Path) -> Path:
    with (d / "manifest.csv").open(newline="") as fh:
        return d / next(csv.DictReader(fh))["folder"]


def test_list_conditions(capsys) -> None:
    code, out, _ = _run(capsys, "synth", "--list-conditions")
    assert code == 0
    for name in ("trunk_compensation", "reduced_elbow_extension", "flexed_fingers", "slow_cycles"):
        assert name in out


def test_round_trip(capsys, synth_dirs, tmp_path) -> None:
    ref = tmp_path / "v1.bbtref"
    code, out, _ = _run(capsys, "reference", "build", "--manifest",
                        str(synth_dirs["healthy"] / "manifest.csv"), "--out", str(ref),
                        "--version", "cli-v1", "--umap-max-frames", "400")  # fmt: skip
    assert code == 0, out
    built = json.loads(out)
    assert built["version"] == "cli-v1" and built["recordings"] == 6 and built["synthetic"]
    assert built["params"]["umap_max_frames"] == 400 and built["umap_frames"] <= 400
    code, out, _ = _run(capsys, "reference", "show", str(ref))
    assert code == 0 and json.loads(out)["content_hash"] == built["content_hash"]

    umap_csv = tmp_path / "umap.csv"
    code, out, _ = _run(capsys, "score", str(_folder(synth_dirs["test"])), "--reference",
                        str(ref), "--umap", str(umap_csv))  # fmt: skip
    assert code == 0
    healthy = json.loads(out)
    assert healthy["scorable"] and healthy["reference_version"] == "cli-v1"
    assert healthy["synthetic_recording"] and healthy["synthetic_reference"]
    assert {"score", "D", "B", "percentile", "frames_used"} <= set(healthy)
    # per-phase scores: every phase, scored or with the reason why not
    assert set(healthy["phases"]) == {"reach", "grasp", "transport", "release", "return"}
    assert all(p["score"] is not None or p["reason"] for p in healthy["phases"].values())
    with umap_csv.open(newline="") as fh:
        assert len(list(csv.reader(fh))) == healthy["frames_used"] + 1

    code, out, _ = _run(capsys, "score", str(_folder(synth_dirs["impaired"])), "--reference",
                        str(ref))  # fmt: skip
    impaired = json.loads(out)
    assert code == 0 and impaired["score"] > max(1.3, healthy["score"])

    code, _, err = _run(capsys, "reference", "build", "--manifest",
                        str(synth_dirs["healthy"] / "manifest.csv"), "--out", str(ref))  # fmt: skip
    assert code == 2 and "immutable" in err


def test_reference_build_refuses_impaired_rows(capsys, synth_dirs, tmp_path) -> None:
    code, _, err = _run(capsys, "reference", "build", "--manifest",
                        str(synth_dirs["impaired"] / "manifest.csv"), "--out",
                        str(tmp_path / "x.bbtref"))  # fmt: skip
    assert code == 2 and "healthy recordings only" in err


def test_score_refuses_a_corrupted_reference(capsys, synth_dirs, tmp_path) -> None:
    bad = tmp_path / "bad.bbtref"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    code, _, err = _run(capsys, "score", str(_folder(synth_dirs["test"])), "--reference", str(bad))
    assert code == 2 and "not a readable BBT Vision reference" in err


def test_synth_unknown_condition_is_a_clear_error(capsys, tmp_path) -> None:
    code, _, err = _run(capsys, "synth", "--condition", "limp", "--out", str(tmp_path))
    assert code == 2 and "list-conditions" in err
