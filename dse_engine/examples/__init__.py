"""The paper's simulation example, eq. (simu_AB)–(simu_C), on its three network cases.

- ``ga``: the ring G_a (1→2→3→4→5→1), a minimal strong digraph; the paper reports
  that Algorithm 1 finds no gains here.
- ``ga_c4prime``: G_a with node 4's sensing strengthened to C4′ (it also measures x_2).
- ``gb``: G_a plus the edge 2→4; the original sensors.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dse_engine.model.problem import Problem

PAPER_CASES = {
    "ga": "paper_ga.json",
    "ga_c4prime": "paper_ga_c4prime.json",
    "gb": "paper_gb.json",
}


def paper_document(case: str) -> dict[str, Any]:
    """The problem document of one paper case ('ga', 'ga_c4prime' or 'gb')."""
    if case not in PAPER_CASES:
        raise ValueError(f"unknown paper case '{case}'; choose one of {', '.join(PAPER_CASES)}")
    text = resources.files(__name__).joinpath(PAPER_CASES[case]).read_text(encoding="utf-8")
    return json.loads(text)


def paper_problem(case: str) -> Problem:
    from dse_engine.model.document import parse_problem  # here: PAPER_CASES (the `dse` parser's choices) needs no numpy

    return parse_problem(paper_document(case))
