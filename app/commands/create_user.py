"""``bbt create-user EMAIL [--role therapist|admin] [--password P]`` (prints a generated one)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("create-user", help="add a therapist or admin account")
    p.add_argument("email")
    p.add_argument("--role", choices=("therapist", "admin"), default="therapist")
    p.add_argument("--password", default=None, help="default: generate and print one")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app import migrate
    from app.config import get_settings
    from app.db import session_scope
    from app.security import new_password
    from app.services.users import UserError, create_user

    get_settings().ensure_dirs()
    migrate.upgrade()
    password = args.password or new_password()
    with session_scope() as session:
        try:
            create_user(session, email=args.email, password=password, role=args.role,
                        one_time=not args.password)  # fmt: skip
        except UserError as exc:
            raise ValueError(str(exc)) from None
        session.commit()
    print(f"created {args.role} {args.email.strip().lower()}")
    if not args.password:
        print(f"one-time password: {password}")
    return 0
