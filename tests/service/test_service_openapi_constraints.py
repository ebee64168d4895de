"""The OpenAPI document's problem-document schema says what validation requires: what it forbids is refused."""

from __future__ import annotations

import jsonschema_rs
import pytest

from dse_engine import ProblemError, paper_document, parse_problem
from service.app import create_app


@pytest.fixture(scope="module")
def components() -> dict:
    return create_app().openapi()["components"]["schemas"]


def problem_schema(components: dict) -> dict:
    """ProblemDocument with its references resolvable (jsonschema_rs, which schemathesis uses too)."""
    return {**components["ProblemDocument"], "components": {"schemas": components}}


@pytest.mark.parametrize("case", ["gb", "ga", "ga_c4prime"])
def test_the_paper_documents_meet_the_schema(components, case):
    assert jsonschema_rs.validator_for(problem_schema(components)).is_valid(paper_document(case))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["system"].update(A=[]), "system.A"),
        (lambda d: d["system"].update(A=[[]]), "system.A"),
        (lambda d: d.update(nodes=[]), "nodes"),
        (lambda d: d["nodes"][0].update(C=[[]]), "nodes[0].C"),
    ],
)
def test_what_the_schema_forbids_validation_refuses(components, change, field):
    document = paper_document("gb")
    change(document)
    assert not jsonschema_rs.validator_for(problem_schema(components)).is_valid(document)
    with pytest.raises(ProblemError) as refused:
        parse_problem(document)
    assert any(error.field.startswith(field.split("[")[0]) for error in refused.value.errors), refused.value.errors


def test_the_rules_jsonschema_cannot_say_are_described(components):
    assert "square" in components["SystemSpec"]["properties"]["A"]["description"]
    assert "unique" in components["ProblemDocument"]["properties"]["nodes"]["description"]
    assert "different nodes" in components["ProblemDocument"]["properties"]["edges"]["description"]
