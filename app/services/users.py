"""Users: create, authenticate, disable; the first-start admin."""

from __future__ import annotations

import datetime as dt
from functools import lru_cache

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import Role, User
from app.security import hash_password, new_password, verify_password


class UserError(ValueError):
    pass


def normalise_email(email: str) -> str:
    email = email.strip().lower()
    if "@" not in email or len(email) > 254 or email.startswith("@"):
        raise UserError("Enter a valid e-mail address.")
    return email


def create_user(session: Session, *, email: str, password: str, role: str = "therapist") -> User:
    email = normalise_email(email)
    if role not in (Role.therapist.value, Role.admin.value):
        raise UserError(f"Unknown role {role!r}.")
    if len(password) < 8:
        raise UserError("The password must have at least 8 characters.")
    if session.scalar(select(User.id).where(User.email == email)) is not None:
        raise UserError("A user with this e-mail already exists.")
    user = User(email=email, password_hash=hash_password(password), role=role)
    session.add(user)
    session.flush()
    return user


def authenticate(session: Session, *, email: str, password: str) -> User | None:
    user = session.scalar(select(User).where(User.email == email.strip().lower()))
    if user is None:
        verify_password(_dummy_hash(), password)  # same cost whether or not the user exists
        return None
    if not user.is_active or not verify_password(user.password_hash, password):
        return None
    user.last_login_at = dt.datetime.now(dt.UTC)
    return user


def set_active(session: Session, *, user: User, active: bool, by: User) -> None:
    if user.id == by.id and not active:
        raise UserError("You cannot disable your own account.")
    user.is_active = active


def set_password(session: Session, *, user: User, password: str) -> None:
    if len(password) < 8:
        raise UserError("The password must have at least 8 characters.")
    user.password_hash = hash_password(password)


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.email)))


def ensure_first_admin(session: Session, *, email: str = "admin@localhost") -> str | None:
    """Create an admin when there are no users; returns its one-time password (else None)."""
    if session.scalar(select(func.count(User.id))):
        return None
    password = new_password()
    create_user(session, email=email, password=password, role=Role.admin.value)
    return password


@lru_cache
def _dummy_hash() -> str:
    return hash_password("not-a-real-password")
