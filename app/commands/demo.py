"""``bbt demo``: load a labelled SYNTHETIC clinic so a newcomer sees a full dashboard.

The demo lives in a var dir of its own (``<var dir>/demo``: SQLite, media, broker), never in
the clinic's database; ``bbt serve --demo`` serves it. ``--check-clinic`` and ``--fix-clinic``
find and undo what an older ``bbt demo`` wrote into the clinic's own database
(``app.services.demo_cleanup``).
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
    g = p.add_mutually_exclusive_group()
    g.add_argument("--check-clinic", action="store_true",
                   help="report synthetic rows an older `bbt demo` left in the clinic's own "
                   "database (changes nothing)")  # fmt: skip
    g.add_argument("--fix-clinic", action="store_true",
                   help="retire a synthetic active reference (restoring the last real one) and "
                   "move synthetic patients out of the clinic database into an archive file "
                   "under the demo's var dir; nothing real is deleted")  # fmt: skip
    p.set_defaults(func=run)


def clinic(args: argparse.Namespace) -> int:
    """``--check-clinic`` / ``--fix-clinic`` on the configured (clinic) database."""
    from app import migrate
    from app.db import session_scope
    from app.services import demo_cleanup, jobs
    from app.services.demo import demo_var_dir

    migrate.upgrade()
    with session_scope() as session:
        found = demo_cleanup.find(session)
        for line in found.lines():
            print(line)
        if not args.fix_clinic or not found.polluted:
            return 1 if found.polluted else 0  # a check fails while polluted (scripts, CI)
        result = demo_cleanup.fix(session, archive_dir=demo_var_dir())
        session.commit()
    if result.retired:
        print(f"Retired the synthetic reference {result.retired} (kept, labelled SYNTHETIC).")
    if result.restored is not None:
        print(f"Reference {result.restored.version} is active again.")
        try:
            jobs.enqueue_rescore(reference_set_id=result.restored.id)
            print(f"Recordings are being re-scored against {result.restored.version}.")
        except jobs.BROKER_ERRORS:
            print("The job queue is unreachable: press “Re-score all recordings” on the "
                  "reference's page once it is back.")  # fmt: skip
    if result.archive is not None:
        print(f"Moved {len(result.removed_patients)} synthetic patients out of the clinic "
              f"database; every row of theirs is in {result.archive}.")  # fmt: skip
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, "check_clinic", False) or getattr(args, "fix_clinic", False):
        return clinic(args)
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
