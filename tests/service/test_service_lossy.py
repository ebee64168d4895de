"""options.link_loss over HTTP: a bad value is a 422 naming its field, as the engine names it."""

from __future__ import annotations

import pytest
from test_service_api import assert_problem

from dse_engine import paper_document


@pytest.mark.parametrize(
    ("link_loss", "field"),
    [
        (1.0, "options.link_loss"),
        ({"1->3": 0.1}, "options.link_loss['1->3']"),  # G_b has no edge 1 → 3
        ({"1->2": -0.5}, "options.link_loss['1->2']"),
    ],
)
def test_a_bad_link_loss_is_refused_naming_its_key(make_client, link_loss, field) -> None:
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = link_loss
    response = make_client().post("/designs", json=document)
    assert [error["field"] for error in assert_problem(response, 422)["errors"]] == [field]


def test_a_link_loss_above_the_floor_is_refused_before_it_is_queued(start_server) -> None:
    """At or above the loss floor no gains are mean-square stable: the server (`dse serve`, real workers) answers
    422 naming options.link_loss and the floor, and queues nothing; below it the design is accepted."""
    server = start_server(workers=1)
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = 0.05
    (error,) = assert_problem(server.client.post("/designs", json=document), 422)["errors"]
    assert error["field"] == "options.link_loss"
    assert "loss floor of this plant and graph is 0.01" in error["message"]
    assert server.client.get("/designs").json()["total"] == 0
    document["options"]["link_loss"] = 0.005
    assert server.client.post("/designs", json=document).status_code == 202
