"""The BBT norms table a clinic loads (app/norms.py, ``bbt norms``). No published values are
in this repository: the rows below are SYNTHETIC test rows, not the articles' numbers."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import pytest

from app import norms
from app.cli import main
from tests.conftest import reset_settings

HEADER = "source,sex,age_from,age_to,hand,mean,sd\n"
SYNTHETIC = HEADER + "adult,female,20,24,right,50,5\nadult,female,25,29,right,48,4\n"
SYNTHETIC += "6-19,male,6,7,left,30,6\n"


def test_a_loaded_row_places_the_block_count() -> None:
    table = norms.read_table(SYNTHETIC)
    assert len(table) == 3 and table[2].source == 1
    line = norms.norms_line(sex="female", birth_year=2000, day=dt.date(2022, 6, 1),
                            hand="right", blocks=40, table=table)  # fmt: skip
    assert line.startswith("40 blocks vs norm 50.0 ± 5.0 (female, 20–24, right hand;")
    assert "Mathiowetz et al. 1985 [1]" in line and line.endswith("-2.0 SD.")
    line = norms.norms_line(sex="male", birth_year=2016, day=dt.date(2023, 1, 1),
                            hand="left", blocks=36, table=table)  # fmt: skip
    assert "[2]" in line and line.endswith("+1.0 SD.")
    line = norms.norms_line(sex="male", birth_year=1990, day=dt.date(2023, 1, 1),
                            hand="right", blocks=36, table=table)  # fmt: skip
    assert line == "No loaded norm for a male aged 33, right hand."


def test_without_a_table_nothing_is_compared() -> None:
    line = norms.norms_line(sex="female", birth_year=1960, day=None, hand="right", blocks=40)
    assert line.startswith("Norms not loaded: no values ship with this version.")
    assert "bbt norms import" in line


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("sex,age_from\nfemale,20\n", "missing column"),
        (HEADER + "adults,female,20,24,right,50,5\n", "line 2: source must be"),
        (HEADER + "adult,woman,20,24,right,50,5\n", "sex must be"),
        (HEADER + "adult,female,18,24,right,50,5\n", "outside 20–94"),
        (HEADER + "6-19,female,6,21,right,50,5\n", "outside 6–19"),
        (HEADER + "adult,female,20,24,right,50,0\n", "must be positive"),
        (HEADER + "adult,female,20,24,right,fifty,5\n", "must be whole years"),
        (SYNTHETIC + "adult,female,24,26,right,49,5\n", "line 5: overlaps the ages of line 2"),
        (HEADER, "no rows"),
    ],
)
def test_a_wrong_table_is_refused_with_the_line(text: str, error: str) -> None:
    with pytest.raises(ValueError, match=error):
        norms.read_table(text)


def test_cli_import_then_show(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                              capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    monkeypatch.setenv("BBT_VAR_DIR", str(tmp_path / "var"))
    reset_settings()
    try:
        assert main(["norms", "show"]) == 1
        bad = tmp_path / "bad.csv"
        bad.write_text(HEADER + "adult,female,20,24,right,50,-1\n")
        assert main(["norms", "import", str(bad)]) == 2
        assert norms.loaded_table(tmp_path / "var") == ()  # nothing half-loaded
        good = tmp_path / "mine.csv"
        good.write_text("\ufeff" + SYNTHETIC)  # a spreadsheet's BOM is fine
        assert main(["norms", "import", str(good)]) == 0
        assert "loaded 3 norm rows" in capsys.readouterr().out
        assert norms.loaded_table(tmp_path / "var") == norms.read_table(SYNTHETIC)
        assert main(["norms", "show"]) == 0
        assert capsys.readouterr().out.splitlines()[1] == "adult,female,20,24,right,50,5"
    finally:
        reset_settings()


def test_admin_pastes_a_table(auth: Any, client: Any) -> None:
    """Admin → Norms: a wrong table changes nothing and names the line; a right one is saved,
    shown back and audited."""
    from app.config import get_settings

    token = auth.login("admin")
    var_dir = get_settings().var_dir
    wrong = SYNTHETIC + "adult,female,22,30,right,49,5\n"
    r = client.post("/admin/norms", data={"table": wrong, "csrf_token": token})
    assert r.status_code == 400 and "line 5: overlaps the ages of line 2" in r.text
    assert norms.loaded_table(var_dir) == () and "adult,female,22,30" in r.text  # kept to fix
    try:
        r = client.post("/admin/norms", data={"table": SYNTHETIC, "csrf_token": token})
        assert r.status_code == 303 and r.headers["location"] == "/admin/norms"
        page = client.get("/admin/norms").text
        assert "Saved 3 norm rows" in page and "3 rows loaded." in page
        assert norms.loaded_table(var_dir) == norms.read_table(SYNTHETIC)
        assert "6-19,male,6,7,left,30,6" in page
        assert "<td>norms</td>" in client.get("/admin/audit").text
    finally:
        (var_dir / norms.TABLE_FILE).unlink(missing_ok=True)
