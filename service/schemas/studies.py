"""/studies: a study request, and the study document with its id and links."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from dse_engine import ProblemDocument, StudyDocument
from dse_engine.studies.changes import canonical
from service import links
from service.schemas.designs import DesignSummary
from service.status import Status
from service.store.records import DesignRecord


class StudyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    problem: ProblemDocument
    changes: list[str | dict[str, Any]] = Field(
        description='Kinds ("add_edge", "add_sensor", "remove_edge", "remove_sensor", "punctual_edge",'
        ' "reliable_edge": every candidate of that kind; punctual_edge: each late edge of options.link_delay on'
        ' time; reliable_edge: each lossy edge of options.link_loss without loss) or explicit'
        ' changes ({"kind": "add_edge", "source": "2", "target": "4"}, {"kind": "add_sensor",'
        ' "node": "4", "row": [0, 1, 0, 0, 0]}). A kind may be spelled with hyphens ("add-edge", as `dse advise`'
        " takes it); the study stores it with underscores.",
        min_length=1,
    )
    objective: Literal["feasible", "fastest", "min_variance"] = "feasible"

    @field_validator("changes")
    @classmethod
    def _canonical_kinds(cls, changes: list[str | dict[str, Any]]) -> list[str | dict[str, Any]]:
        return [canonical(entry) for entry in changes]


class StudyLinks(BaseModel):
    self: str
    cancel: str
    ranking: str
    events: str = Field(description="Progress as server-sent events (text/event-stream).")

    @classmethod
    def of(cls, study_id: int) -> StudyLinks:
        return cls(**links.study_links(study_id))


class StudyDetail(StudyDocument):
    """The study document: ranked results so far (each with the floors its network and sensors allow), the best,
    and what it buys in a sentence."""

    id: int
    created_at: datetime
    failed_designs: list[int] = Field(description="Candidate designs whose run failed; they are not ranked.")
    links: StudyLinks


class StudySummary(BaseModel):
    id: int
    status: Status
    objective: str
    total: int
    created_at: datetime
    links: StudyLinks


class StudyPage(BaseModel):
    items: list[StudySummary]
    total: int
    limit: int
    offset: int


class StudyStatusEvent(BaseModel):
    """The data of a ``status`` event of ``GET /studies/{id}/events``: the study's status as it changed."""

    id: int
    status: Status
    objective: str
    designs: int = Field(description="The study's designs: the base problem's and one per candidate.")
    finished: int = Field(description="How many of them have ended.")


class StudyDesignEvent(DesignSummary):
    """The data of a ``design`` event of ``GET /studies/{id}/events``: one of the study's designs has ended."""

    change: dict[str, Any] | None = Field(description="The candidate's change; null for the base problem.")

    @classmethod
    def of(cls, design: DesignRecord) -> StudyDesignEvent:
        return cls(**dict(DesignSummary.of(design)), change=design.study_change)
