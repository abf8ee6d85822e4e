"""Failed-login throttling (per account and per address, 429 + Retry-After, reset by a success)
and the bound on concurrent password hashing."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from app import security
from app.services import users

from .conftest import PASSWORD, csrf


def _try(client: Any, email: str, password: str) -> Any:
    return client.post(
        "/login", data={"email": email, "password": password, "csrf_token": csrf(client)}
    )


@pytest.fixture()
def hashes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts password verifications (argon2 runs)."""
    calls: list[int] = []
    real = users.verify_password

    def counting(h: str, p: str) -> bool:
        calls.append(1)
        return real(h, p)

    monkeypatch.setattr(users, "verify_password", counting)
    return calls


def test_account_locked_after_five_failures(
    auth: Any, client: Any, db: Any, hashes: list[int]
) -> None:
    user = auth.make_user("therapist")
    for _ in range(5):
        assert _try(client, user.email, "wrong password here").status_code == 401
    assert len(hashes) == 5
    r = _try(client, user.email, PASSWORD)  # even the right password waits
    assert r.status_code == 429
    assert 1 <= int(r.headers["Retry-After"]) <= 15 * 60
    assert "Too many failed logins" in r.text
    assert len(hashes) == 5  # refused before any hashing
    # another account from the same address is not locked (address limit is 20)
    auth.make_user("admin")
    assert _try(client, "admin@clinic.test", PASSWORD).status_code == 303


def test_success_resets_the_account_counter(auth: Any, client: Any, db: Any) -> None:
    user = auth.make_user("therapist")
    for _ in range(4):
        assert _try(client, user.email, "wrong password here").status_code == 401
    assert _try(client, user.email, PASSWORD).status_code == 303
    for _ in range(4):
        assert _try(client, user.email, "wrong password here").status_code == 401


def test_address_locked_after_twenty_failures(auth: Any, client: Any, db: Any) -> None:
    auth.make_user("therapist")
    for i in range(20):  # different (even unknown) accounts, one address
        assert _try(client, f"guess{i}@clinic.test", "wrong password").status_code == 401
    r = _try(client, "therapist@clinic.test", PASSWORD)
    assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1


def test_unknown_accounts_are_throttled_too(client: Any, db: Any) -> None:
    codes = [_try(client, "nobody@clinic.test", "wrong password").status_code for _ in range(6)]
    assert codes == [401] * 5 + [429]


def test_concurrent_hashing_is_bounded(monkeypatch: pytest.MonkeyPatch, web_env: Any) -> None:
    """40 logins at once run at most ``password_hash_concurrency`` (2) argon2 hashes at once."""
    running, peak = [0], [0]
    lock = threading.Lock()

    class SlowHasher:
        def verify(self, _hash: str, _password: str) -> bool:
            with lock:
                running[0] += 1
                peak[0] = max(peak[0], running[0])
            time.sleep(0.02)
            with lock:
                running[0] -= 1
            return True

    monkeypatch.setattr(security, "hasher", lambda: SlowHasher())
    threads = [
        threading.Thread(target=security.verify_password, args=("h", "p")) for _ in range(40)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert peak[0] == 2


def test_busy_hasher_answers_503(monkeypatch: pytest.MonkeyPatch, auth: Any, client: Any) -> None:
    user = auth.make_user("therapist")
    monkeypatch.setattr(security, "HASH_WAIT_S", 0.05)
    slots = security._slots(2)
    assert slots.acquire(timeout=1) and slots.acquire(timeout=1)
    try:
        r = _try(client, user.email, PASSWORD)
    finally:
        slots.release()
        slots.release()
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
