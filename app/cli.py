"""The ``bbt`` command. Each subcommand lives in ``app/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser with ``set_defaults(func=...)``; ``func(args)``
returns the exit status. Pipeline errors become one plain line on stderr and status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys

from worker.pipeline.errors import PipelineError


def build_parser() -> argparse.ArgumentParser:
    from app import commands

    parser = argparse.ArgumentParser(prog="bbt", description="BBT Vision")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details to stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if not mod.name.startswith("_"):
            importlib.import_module(f"app.commands.{mod.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except PipelineError as exc:
        print(f"error: {exc.reason}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
