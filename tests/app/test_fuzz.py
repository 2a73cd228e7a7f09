"""Schema-driven fuzzing (schemathesis) of a real server against its own OpenAPI document.

For every operation, bounded positive (schema-valid) and negative (schema-violating) examples
are sent to a uvicorn on loopback; each response must not be a 5xx and must conform to the
document: a declared status code, a declared content type, a body matching the declared
schema and the declared headers."""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.app.test_server import Server

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance, response_headers_conformance]
EXAMPLES = {schemathesis.GenerationMode.POSITIVE: 12, schemathesis.GenerationMode.NEGATIVE: 8}
OPERATIONS = [
    ("POST", "/v1/plans"), ("POST", "/v1/simulations"), ("POST", "/v1/maps"),
    ("GET", "/v1/maps"), ("GET", "/v1/maps/{map_id}"), ("DELETE", "/v1/maps/{map_id}"),
    ("GET", "/livez"), ("GET", "/readyz"), ("GET", "/metrics"),
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp: Path = tmp_path_factory.mktemp("fuzz")
    # Modest limits keep generated requests cheap; they are part of the document's contract
    # anyway (413 and 422 are declared everywhere).
    s = Server(tmp, tmp / "fuzz.db", TRACKPLAN_MAX_CELLS="20000",
               TRACKPLAN_REQUEST_TIMEOUT="20", TRACKPLAN_QUEUE_LIMIT="16").start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def schema(server: Server):
    return schemathesis.openapi.from_url(f"{server.url}/openapi.json")


def test_the_document_lists_every_operation(schema) -> None:
    found = {(op.ok().method.upper(), op.ok().path) for op in schema.get_all_operations()}
    assert set(OPERATIONS) <= found


# Operations without parameters or body have nothing to get wrong: positive only.
CASES = [(mode, method, path) for mode in EXAMPLES for method, path in OPERATIONS
         if mode is schemathesis.GenerationMode.POSITIVE or method != "GET" or "{" in path]


@pytest.mark.parametrize(("mode", "method", "path"), CASES,
                         ids=[f"{m.value}-{meth}-{p}" for m, meth, p in CASES])
def test_fuzz_operation(schema, server: Server, mode, method: str, path: str) -> None:
    operation = schema[path][method]

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(max_examples=EXAMPLES[mode], deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    def run(case) -> None:
        case.call_and_validate(base_url=server.url, checks=CHECKS, timeout=60)

    run()
