"""``bbt demo``: load a labelled SYNTHETIC clinic so a newcomer sees a full dashboard.

The demo lives in a var dir of its own (``<var dir>/demo``: SQLite, media, broker), never in
the clinic's database; ``bbt serve --demo`` serves it.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="load a synthetic clinic (reference + 2 patients × 3 visits) into its own var dir; "
        "see it with `bbt serve --demo`",
    )
    p.add_argument("--healthy", type=int, default=8, help="synthetic healthy subjects")
    p.add_argument("--seconds", type=float, default=40.0, help="seconds per synthetic recording")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.commands.serve import bootstrap
    from app.db import session_scope
    from app.services.demo import load_demo, use_demo_settings

    folder = use_demo_settings()
    print(
        f"The demo clinic gets its own folder, {folder} (database, media): the clinic's "
        "database is not touched.",
        flush=True,
    )
    bootstrap()
    with session_scope() as session:
        result = load_demo(
            session,
            healthy_subjects=args.healthy,
            duration_s=args.seconds,
            say=lambda m: print(m, flush=True),
        )
        session.commit()
    print(
        f"SYNTHETIC demo clinic loaded: reference {result.reference_version}, patients "
        f"{', '.join(result.patients)} ({result.recordings} recordings). "
        "Run `bbt serve --demo` to see it."
    )
    return 0
