"""Users: create, authenticate, change and reset passwords, roles, disable; the first admin.

Every account keeps at least one active admin: disabling or demoting the last one is refused.
A one-time password (the first admin's, one an admin set or reset) must be changed before the
account can do anything else (``User.must_change_password``, enforced in ``app/deps.py``).
"""

from __future__ import annotations

import datetime as dt
from functools import lru_cache

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app import passwords
from app.models import Role, User
from app.security import hash_password, new_password, verify_password
from app.services import sessions

FIRST_ADMIN_EMAIL = "admin@localhost"
ROLES = (Role.therapist.value, Role.admin.value)


class UserError(ValueError):
    pass


class WrongPasswordError(UserError):
    """The current password given to change it is wrong."""


def normalise_email(email: str) -> str:
    email = email.strip().lower()
    if "@" not in email or len(email) > 254 or email.startswith("@"):
        raise UserError("Enter a valid e-mail address.")
    return email


def check_password_policy(password: str, *, email: str) -> None:
    try:
        passwords.check(password, email=email)
    except passwords.PasswordPolicyError as exc:
        raise UserError(str(exc)) from None


def create_user(
    session: Session,
    *,
    email: str,
    password: str,
    role: str = "therapist",
    one_time: bool = False,
) -> User:
    """A new account (flushed). ``one_time``: the password must be changed at first login."""
    email = normalise_email(email)
    if role not in ROLES:
        raise UserError(f"Unknown role {role!r}.")
    check_password_policy(password, email=email)
    if session.scalar(select(User.id).where(User.email == email)) is not None:
        raise UserError("A user with this e-mail already exists.")
    user = User(
        email=email,
        password_hash=hash_password(password),
        role=role,
        must_change_password=one_time,
    )
    session.add(user)
    session.flush()
    return user


def find_for_login(session: Session, *, email: str) -> User | None:
    """The active account with this e-mail, if any (no password check)."""
    user = session.scalar(select(User).where(User.email == email.strip().lower()[:254]))
    return user if user is not None and user.is_active else None


def check_password(user: User | None, password: str) -> bool:
    """Whether ``password`` is ``user``'s; costs the same when there is no such user."""
    if user is None:
        verify_password(_dummy_hash(), password)
        return False
    return verify_password(user.password_hash, password)


def record_login(user: User) -> None:
    user.last_login_at = dt.datetime.now(dt.UTC)


def authenticate(session: Session, *, email: str, password: str) -> User | None:
    user = find_for_login(session, email=email)
    if not check_password(user, password):
        return None
    assert user is not None
    record_login(user)
    return user


def _active_admins(session: Session) -> int:
    q = select(func.count(User.id)).where(User.role == Role.admin.value, User.is_active)
    return int(session.scalar(q) or 0)


def _keep_an_admin(session: Session, user: User) -> None:
    if user.is_admin and user.is_active and _active_admins(session) <= 1:
        raise UserError("This is the last active admin: make another admin first.")


def set_active(session: Session, *, user: User, active: bool, by: User) -> None:
    """Enable or disable; disabling ends all the user's logins (enabling revives none)."""
    if not active:
        if user.id == by.id:
            raise UserError("You cannot disable your own account.")
        _keep_an_admin(session, user)
        sessions.revoke_all(session, user_id=user.id)
    user.is_active = active


def set_role(session: Session, *, user: User, role: str) -> None:
    if role not in ROLES:
        raise UserError(f"Unknown role {role!r}.")
    if role != Role.admin.value:
        _keep_an_admin(session, user)
    user.role = role


def set_password(session: Session, *, user: User, password: str, one_time: bool = False) -> None:
    """A new password (policy checked); ends all the user's logins."""
    check_password_policy(password, email=user.email)
    user.password_hash = hash_password(password)
    user.must_change_password = one_time
    user.password_changed_at = dt.datetime.now(dt.UTC)
    sessions.revoke_all(session, user_id=user.id)


def change_own_password(session: Session, *, user: User, current: str, new: str) -> None:
    """The user's own change: the current password is checked, the new one must differ."""
    if not check_password(user, current):
        raise WrongPasswordError("The current password is wrong.")
    if new == current:
        raise UserError("The new password must differ from the current one.")
    set_password(session, user=user, password=new)


def reset_password(session: Session, *, user: User) -> str:
    """An admin's reset: a one-time password (returned, to be shown once); logins ended."""
    password = one_time_password(user.email)
    set_password(session, user=user, password=password, one_time=True)
    return password


def one_time_password(email: str) -> str:
    """A random password that passes the policy (a random one almost always does at once)."""
    while True:
        password = new_password()
        try:
            passwords.check(password, email=email)
        except passwords.PasswordPolicyError:
            continue
        return password


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.email)))


def ensure_first_admin(session: Session, *, email: str = FIRST_ADMIN_EMAIL) -> str | None:
    """Create an admin when there are no users; returns its one-time password (else None)."""
    if session.scalar(select(func.count(User.id))):
        return None
    password = one_time_password(email)
    create_user(session, email=email, password=password, role=Role.admin.value, one_time=True)
    return password


@lru_cache
def _dummy_hash() -> str:
    return hash_password("not-a-real-password")
