"""Every route of the OpenAPI schema, fuzzed with schemathesis on a live server (PostgreSQL),
as a logged-in admin with a CSRF header: no input may produce a server error (5xx).

Bounded: a fixed number of generated requests per operation, derandomized so a failure
reproduces. Huge ids, NUL bytes and odd query strings are what the generator tries first.
"""

from __future__ import annotations

import re
from typing import Any

import pytest

from tests.conftest import PASSWORD

EXAMPLES = 12
SKIP = {  # would end the session (or the password) the rest of the run uses
    ("POST", "/logout"),
    ("POST", "/account/password"),
    ("POST", "/admin/users/{user_id}/password"),
}


def _session(base: str, email: str) -> Any:
    import requests

    s = requests.Session()
    token = re.search(r'csrf-token" content="([^"]+)"', s.get(f"{base}/login").text)
    assert token
    r = s.post(
        f"{base}/login",
        data={"email": email, "password": PASSWORD, "csrf_token": token.group(1)},
        allow_redirects=False,
    )
    assert r.status_code == 303, r.text
    page = s.get(f"{base}/patients")
    token = re.search(r'csrf-token" content="([^"]+)"', page.text)
    assert token
    s.headers["X-CSRF-Token"] = token.group(1)
    return s


@pytest.mark.slow
def test_no_input_gives_a_server_error(app: Any, live_server: str, auth: Any, factory: Any) -> None:
    import schemathesis

    admin = auth.make_user("admin")
    visit = factory("visit")
    factory("recording", visit=visit, status="done")
    schema = schemathesis.openapi.from_dict(app.openapi())
    failures: list[str] = []
    for result in schema.get_all_operations():
        op = result.ok()
        if (op.method.upper(), op.path) not in SKIP:
            failures += _fuzz(op, _session(live_server, admin.email), live_server)
    assert failures == [], "\n".join(failures[:20])


def _fuzz(op: Any, session: Any, base: str) -> list[str]:
    """EXAMPLES generated requests to one operation; the ones answered 5xx."""
    from hypothesis import HealthCheck, given, settings

    failures: list[str] = []

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(case=op.as_strategy())
    def run(case: Any) -> None:
        r = case.call(base_url=base, session=session, allow_redirects=False)
        if r.status_code >= 500:
            failures.append(f"{case.method} {r.request.url} -> {r.status_code}")

    run()
    return failures
