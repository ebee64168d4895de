"""schemathesis against the app's OpenAPI schema: generated requests (valid ones
and invalid ones) to every operation of the real server, with API keys on and
small size limits so that the designs it submits are cheap. Every response must
be a non-5xx that matches the schema: status code, content type, headers and body;
requests without a valid key must get 401.

One check is left out: ``positive_data_acceptance`` expects every schema-valid body
to be accepted, but JSON Schema cannot say that A is square or that an edge names
an existing node; the engine's validation answers those with a documented 422.

Run with ``-s`` to see how many cases ran and which statuses they got."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.config import SchemathesisConfig
from service_support import Server

from service.app import create_app
from service.config import Settings

# Small problems only: fuzzed designs must finish quickly on one worker.
SMALL = {
    "max_states": 3,
    "max_nodes": 3,
    "max_edges": 6,
    "max_inputs": 2,
    "max_outputs_per_node": 2,
    "max_stacked_states": 9,
    "max_full_stacked_states": 9,
    "max_simulation_steps": 200,
    "max_body_bytes": 20_000,
}
EXAMPLES_PER_OPERATION = 25
# What refuses a schema-violating request: schemathesis's list, and 413 for a generated body above max_body_bytes.
REJECTIONS = ["400", "401", "403", "404", "405", "406", "409", "413", "415", "422", "428", "429", "5xx"]
KEY = "schemathesis-key"

statuses: Counter[tuple[str, int]] = Counter()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("schema")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1, api_keys=KEY, **SMALL)
    try:
        yield server
    finally:
        server.stop()
        by_status: Counter[int] = Counter()
        for (_, status), count in statuses.items():
            by_status[status] += count
        operations = len({operation for operation, _ in statuses})
        counts = dict(sorted(by_status.items()))
        print(f"\nschemathesis: {by_status.total()} cases, {operations} operations, statuses {counts}")


# The schema the server serves, built from the same code without starting anything.
# schemathesis sends the key where the schema asks for it (the HTTPBearer scheme) and
# leaves it out, or garbles it, in the cases that test the authentication itself.
schema = schemathesis.openapi.from_dict(
    create_app(Settings(database_url="sqlite://", **SMALL)).openapi(),
    config=SchemathesisConfig.from_dict(
        {
            "auth": {"openapi": {"HTTPBearer": {"bearer": KEY}}},
            "checks": {"negative_data_rejection": {"expected-statuses": REJECTIONS}},
        }
    ),
)


@schema.parametrize()
@settings(
    max_examples=EXAMPLES_PER_OPERATION,
    deadline=None,
    derandomize=True,  # the same cases on every run, in CI too
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.function_scoped_fixture],
)
def test_every_response_is_documented_and_no_5xx(case: schemathesis.Case, server: Server) -> None:
    response = case.call_and_validate(
        base_url=server.base_url,
        excluded_checks=[schemathesis.checks.positive_data_acceptance],
    )
    statuses[(case.operation.label, response.status_code)] += 1  # by operation, whatever the path parameters
