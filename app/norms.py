"""Published Box and Block Test norms by age and sex, and the line the report shows.

Only values transcribed from the cited sources may be compared with. The source tables could
not be obtained while this version was written, so no values ship with the code (none typed
from memory); a clinic loads them from its own copy of the articles with
``bbt norms import FILE.csv`` (``read_table`` checks every row), stored as
``<var_dir>/norms.csv``. Until then the report says the norms are not loaded, beside the
citations.

CSV columns (header required): ``source`` ("adult" = CITATIONS[0], "6-19" = CITATIONS[1]),
``sex`` (female|male), ``age_from``, ``age_to`` (years, inclusive), ``hand`` (right|left),
``mean``, ``sd`` (blocks in 60 s).
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import logging
from dataclasses import dataclass
from pathlib import Path

CITATIONS = (
    "Mathiowetz V, Volland G, Kashman N, Weber K. Adult norms for the Box and Block Test of "
    "manual dexterity. Am J Occup Ther. 1985;39(6):386–391. doi:10.5014/ajot.39.6.386",
    "Mathiowetz V, Federman S, Wiemer D. Box and Block Test of manual dexterity: norms for "
    "6–19 year olds. Can J Occup Ther. 1985;52(5):241–245.",
)
# source name -> (index into CITATIONS, ages the article covers)
SOURCES = {"adult": (0, (20, 94)), "6-19": (1, (6, 19))}
COLUMNS = ("source", "sex", "age_from", "age_to", "hand", "mean", "sd")
TABLE_FILE = "norms.csv"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Norm:
    """One published row: mean and SD of blocks in 60 s for a sex, age range and hand."""

    sex: str  # "female" | "male"
    age_from: int
    age_to: int  # inclusive
    hand: str  # "right" | "left"
    mean: float
    sd: float
    source: int  # index into CITATIONS


def read_table(text: str) -> tuple[Norm, ...]:
    """Parse and check a norms CSV (see the module docstring).

    Raises:
        ValueError: naming the line and what is wrong: a missing column, an unknown source,
            sex or hand, ages outside the article's range, a non-positive mean or SD, or two
            rows for the same source, sex, hand and overlapping ages.
    """
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"norms CSV: missing column(s) {', '.join(missing)}; need {COLUMNS}")
    rows: list[tuple[str, Norm]] = []
    for line, r in enumerate(reader, start=2):
        where = f"norms CSV line {line}"
        if r["source"] not in SOURCES:
            raise ValueError(f"{where}: source must be one of {', '.join(SOURCES)}")
        index, (lo, hi) = SOURCES[r["source"]]
        if r["sex"] not in ("female", "male") or r["hand"] not in ("right", "left"):
            raise ValueError(f"{where}: sex must be female|male and hand right|left")
        try:
            n = Norm(r["sex"], int(r["age_from"]), int(r["age_to"]), r["hand"],
                     float(r["mean"]), float(r["sd"]), index)  # fmt: skip
        except (TypeError, ValueError):
            raise ValueError(f"{where}: ages must be whole years, mean and sd numbers") from None
        if not lo <= n.age_from <= n.age_to <= hi:
            raise ValueError(f"{where}: ages {n.age_from}–{n.age_to} outside {lo}–{hi}")
        if not (n.mean > 0 and n.sd > 0):
            raise ValueError(f"{where}: mean and sd must be positive")
        for other_line, o in rows:
            same = (o.source, o.sex, o.hand) == (n.source, n.sex, n.hand)
            if same and o.age_from <= n.age_to and n.age_from <= o.age_to:
                raise ValueError(f"{where}: overlaps the ages of {other_line}")
        rows.append((f"line {line}", n))
    if not rows:
        raise ValueError("norms CSV: no rows")
    return tuple(n for _, n in rows)


_cache: dict[Path, tuple[float, tuple[Norm, ...]]] = {}


def loaded_table(var_dir: Path) -> tuple[Norm, ...]:
    """The clinic's loaded norms (``<var_dir>/norms.csv``), or () when none are loaded.

    Re-read when the file changes (``bbt norms import`` while the app runs)."""
    path = var_dir / TABLE_FILE
    try:
        mtime = path.stat().st_mtime
    except FileNotFoundError:
        return ()
    hit = _cache.get(path)
    if hit is None or hit[0] != mtime:
        try:
            hit = (mtime, read_table(path.read_text(encoding="utf-8-sig")))
        except ValueError as exc:  # edited by hand since the import: compare with nothing
            log.error("%s ignored: %s", path, exc)
            hit = (mtime, ())
        _cache[path] = hit
    return hit[1]


def store(var_dir: Path, text: str) -> tuple[Norm, ...]:
    """Check ``text`` (``read_table``; ValueError when wrong, nothing stored) and make it the
    clinic's table, atomically: a report never reads half a file."""
    table = read_table(text)
    var_dir.mkdir(parents=True, exist_ok=True)
    tmp = var_dir / f"{TABLE_FILE}.tmp"
    tmp.write_text(text.lstrip("\ufeff"), encoding="utf-8")
    tmp.replace(var_dir / TABLE_FILE)
    return table


def as_csv(table: tuple[Norm, ...]) -> str:
    """``table`` in the import format."""
    names = {i: name for name, (i, _) in SOURCES.items()}
    rows = [",".join(COLUMNS)] + [
        f"{names[n.source]},{n.sex},{n.age_from},{n.age_to},{n.hand},{n.mean:g},{n.sd:g}"
        for n in table
    ]
    return "\n".join(rows) + "\n"


def lookup(table: tuple[Norm, ...], sex: str, age: int, hand: str) -> Norm | None:
    """The row of ``table`` for a sex, age (years) and hand, or None."""
    for n in table:
        if n.sex == sex and n.hand == hand and n.age_from <= age <= n.age_to:
            return n
    return None


def age_at(birth_year: int | None, day: dt.date) -> int | None:
    """Age in whole years at ``day`` from a birth year only: may be one year too high."""
    return None if birth_year is None else day.year - birth_year


def norms_line(
    *,
    sex: str | None,
    birth_year: int | None,
    day: dt.date | None,
    hand: str,
    blocks: int,
    table: tuple[Norm, ...] = (),
) -> str:
    """What the report says about one block count against the norms in ``table``."""
    missing = [w for w, v in (("birth year", birth_year), ("sex", sex)) if not v]
    if missing:
        return f"Not compared with norms: the patient's {' and '.join(missing)} is not recorded."
    if sex not in ("female", "male"):
        return "Not compared with norms: the published norms are given for females and males."
    age = age_at(birth_year, day or dt.date.today())
    if age is None or not 6 <= age <= 94:
        return f"Not compared with norms: they cover ages 6 to 94 (patient {age})."
    if not table:
        return (
            "Norms not loaded: no values ship with this version. An admin loads the published "
            "tables from the clinic's copy of the articles (bbt norms import, see README)."
        )
    n = lookup(table, sex, age, hand)
    if n is None:
        return f"No loaded norm for a {sex} aged {age}, {hand} hand."
    z = (blocks - n.mean) / n.sd
    first_author = CITATIONS[n.source].split(",")[0].split()[0]
    return (
        f"{blocks} blocks vs norm {n.mean:.1f} ± {n.sd:.1f} ({sex}, {n.age_from}–{n.age_to}, "
        f"{hand} hand; {first_author} et al. 1985 [{n.source + 1}]): {z:+.1f} SD."
    )
