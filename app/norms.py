"""Published Box and Block Test norms by age and sex, and the line the report shows.

Only values transcribed from the cited source may go into ``TABLES`` (a row: sex, age range,
hand, mean, SD). The source tables could not be obtained while this version was written, so
``TABLES`` is empty and the report says "norms not available in this version" beside the
citation, rather than showing numbers typed from memory. Filling ``TABLES`` from the articles
(Table 2 of each) is all that is needed to show them.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

CITATIONS = (
    "Mathiowetz V, Volland G, Kashman N, Weber K. Adult norms for the Box and Block Test of "
    "manual dexterity. Am J Occup Ther. 1985;39(6):386–391. doi:10.5014/ajot.39.6.386",
    "Mathiowetz V, Federman S, Wiemer D. Box and Block Test of manual dexterity: norms for "
    "6–19 year olds. Can J Occup Ther. 1985;52(5):241–245.",
)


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


TABLES: tuple[Norm, ...] = ()  # transcribed rows only; see the module docstring


def lookup(sex: str | None, age: int | None, hand: str) -> Norm | None:
    """The published row for a sex, age (years) and hand, or None."""
    for n in TABLES:
        if n.sex == sex and n.hand == hand and age is not None and n.age_from <= age <= n.age_to:
            return n
    return None


def age_at(birth_year: int | None, day: dt.date) -> int | None:
    """Age in whole years at ``day`` from a birth year only: may be one year too high."""
    return None if birth_year is None else day.year - birth_year


def norms_line(
    *, sex: str | None, birth_year: int | None, day: dt.date | None, hand: str, blocks: int
) -> str:
    """What the report says about one block count against the norms."""
    missing = [w for w, v in (("birth year", birth_year), ("sex", sex)) if not v]
    if missing:
        return f"Not compared with norms: the patient's {' and '.join(missing)} is not recorded."
    if sex not in ("female", "male"):
        return "Not compared with norms: the published norms are given for females and males."
    age = age_at(birth_year, day or dt.date.today())
    if age is not None and not 6 <= age <= 94:
        return f"Not compared with norms: they cover ages 6 to 94 (patient {age})."
    if not TABLES:
        return "Norms not available in this version."
    n = lookup(sex, age, hand)
    if n is None:
        return "No published norm for this age, sex and hand."
    z = (blocks - n.mean) / n.sd if n.sd else float("nan")
    return (
        f"{blocks} blocks vs norm {n.mean:.1f} ± {n.sd:.1f} ({sex}, {n.age_from}–{n.age_to}, "
        f"{hand} hand): {z:+.1f} SD."
    )
