"""Property-based run of the REST API against its own OpenAPI schema (schemathesis): no
server error (5xx) and every response conforms to the documented schema.  Bounded for CI
(``SCHEMATHESIS_MAX_EXAMPLES``, default 25 per operation, a few hundred requests)."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis", reason="schemathesis is in the test extra")
from hypothesis import HealthCheck, settings  # noqa: E402

from cdpr.config import load_robot  # noqa: E402
from server.serve import rest_in_thread  # noqa: E402
from server.service import Service, ServiceConfig, load_or_create_token  # noqa: E402

MAX_EXAMPLES = int(os.environ.get("SCHEMATHESIS_MAX_EXAMPLES", "25"))
_TOKEN: dict[str, str] = {}


@contextlib.contextmanager
def _served(tmp: Path) -> Iterator[str]:
    token, _ = load_or_create_token(tmp / "token")
    _TOKEN["value"] = token
    svc = Service(load_robot("micarosi"), ServiceConfig(rate_hz=250.0, bus=None, record_dir=str(tmp / "rec")))
    svc.start()
    try:
        with rest_in_thread(svc, token) as url:
            yield url
    finally:
        svc.close()


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):  # type: ignore[no-untyped-def]
    with _served(tmp_path_factory.mktemp("schema")) as url:
        import httpx

        for _ in range(100):  # uvicorn is up when the schema answers
            try:
                httpx.get(f"{url}/openapi.json", timeout=1.0)
                break
            except httpx.HTTPError:
                threading.Event().wait(0.05)
        yield schemathesis.openapi.from_url(f"{url}/openapi.json")


def test_api_conforms_to_its_schema(api_schema) -> None:  # type: ignore[no-untyped-def]
    """Every operation, ``MAX_EXAMPLES`` generated requests each (the pytest plugin of
    schemathesis does not run under pytest 9, so the operations are driven directly)."""
    from hypothesis import given
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        response_schema_conformance,
        status_code_conformance,
    )

    # the two properties: no 5xx, responses as documented.  Not checked: that every
    # schema-valid request is accepted -- a trajectory that is valid JSON can still leave the
    # workspace, and its 422 with the reason is the intended answer.
    checks = [
        not_a_server_error,
        response_schema_conformance,
        status_code_conformance,
        content_type_conformance,
    ]
    auth = {"Authorization": f"Bearer {_TOKEN['value']}"}
    ops = [r.ok() for r in api_schema.get_all_operations()]
    assert len(ops) >= 12
    for op in ops:
        if op.path == "/ws/state":  # a websocket, not an HTTP operation
            continue

        @given(case=op.as_strategy())
        @settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck),
                  database=None)  # fmt: skip
        def run(case) -> None:  # type: ignore[no-untyped-def]
            case.call_and_validate(headers=auth, checks=checks)

        run()
