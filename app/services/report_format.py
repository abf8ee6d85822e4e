"""Number formatting for the report pages, as the templates' ``m`` (in Python, not Jinja
macros: a three-visit report formats some 400 numbers, and a macro call costs several times a
Python call)."""

from __future__ import annotations

DASH = "—"  # a missing value
MINUS = "−"  # U+2212: a minus sign that does not break from its number


def n(x: float | int | None, f: str = "%.2f") -> str:
    """``x`` formatted with ``f`` (printf style), or an em dash for None."""
    return DASH if x is None else f % x


def signed(x: float | int | None, f: str = "%+.2f") -> str:
    """``x`` with its sign (``f`` should carry ``+``), a real minus sign, or an em dash."""
    return DASH if x is None else (f % x).replace("-", MINUS)


def num(x: float | int | None, f: str = "%.2f") -> str:
    """``n`` with a real minus sign (negative measures such as SPARC)."""
    return DASH if x is None else (f % x).replace("-", MINUS)
