"""``bbt norms import FILE.csv`` / ``bbt norms show``: the clinic's published BBT norms.

No norm values ship with the code; an admin transcribes them from the clinic's copy of the
cited articles (``app.norms``, which says the CSV's columns) and loads them here or on the
Admin → Norms page. The report compares block counts with them from then on.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("norms", help="load or show the published BBT norms the report uses")
    verbs = p.add_subparsers(dest="verb", required=True)
    imp = verbs.add_parser("import", help="check a norms CSV and make it the clinic's table")
    imp.add_argument("file", type=Path)
    imp.set_defaults(func=run_import)
    verbs.add_parser("show", help="print the loaded table").set_defaults(func=run_show)


def run_import(args: argparse.Namespace) -> int:
    from app import norms
    from app.config import get_settings

    var_dir = get_settings().var_dir
    table = norms.store(var_dir, args.file.read_text(encoding="utf-8-sig"))  # ValueError: 2
    print(f"loaded {len(table)} norm rows into {var_dir / norms.TABLE_FILE}")
    for i, c in enumerate(norms.CITATIONS):
        print(f"  [{i + 1}] {sum(n.source == i for n in table)} rows: {c}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from app import norms
    from app.config import get_settings

    table = norms.loaded_table(get_settings().var_dir)
    if not table:
        print("no norms loaded (bbt norms import FILE.csv)")
        return 1
    print(norms.as_csv(table), end="")
    return 0
