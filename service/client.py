"""A small Python client of the dse service, for notebooks and pipelines.

::

    from dse_engine import paper_document
    from service.client import DseClient

    with DseClient("http://127.0.0.1:8000") as dse:
        design = dse.submit(paper_document("gb"), idempotency_key="gb-1")
        done = dse.wait(design["id"], on_progress=print)     # each history row: index, objective, …
        if done["outcome"] == "feasible":
            gains = dse.gains(design["id"])                  # W, L, M and verification
            mat = dse.gains(design["id"], format="mat")      # bytes for MATLAB's load

Every method returns the JSON the service answers (a dict) or, for files and
pictures, the bytes. Every error response of the service raises :class:`DseError`
with its problem+json fields; network failures raise httpx's ``TransportError``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from types import TracebackType
from typing import Any, Literal, Self, overload

import httpx
from pydantic import BaseModel

from service.status import Status

GainsFormat = Literal["json", "npz", "mat"]
ImageFormat = Literal["png", "svg"]
Document = Mapping[str, Any] | BaseModel


class DseError(Exception):
    """An error response of the service (an RFC 9457 problem document).

    Attributes
    ----------
    status : int
        The HTTP status, e.g. 404, 409 or 422.
    title, detail : str
        What went wrong, and why in a sentence that says what to do.
    errors : list of dict
        ``{"field": ..., "message": ...}`` for each invalid field, e.g. ``nodes[3].C``; empty otherwise.
    """

    def __init__(self, status: int, title: str, detail: str, errors: Sequence[Mapping[str, str]] = ()):
        super().__init__(status, title, detail)
        self.status = status
        self.title = title
        self.detail = detail
        self.errors = [dict(error) for error in errors]

    def __str__(self) -> str:
        return f"{self.status} {self.title}: {self.detail}"

    @classmethod
    def from_response(cls, response: httpx.Response) -> DseError:
        try:
            body = response.json()
        except ValueError:
            body = None
        if not isinstance(body, dict):  # not a problem document, e.g. a proxy's error page
            return cls(response.status_code, response.reason_phrase, response.text[:500] or response.reason_phrase)
        return cls(
            int(body.get("status", response.status_code)),
            str(body.get("title", response.reason_phrase)),
            str(body.get("detail", "")),
            body.get("errors") or (),
        )


class DseClient:
    """The service at ``base_url``, e.g. ``http://127.0.0.1:8000``.

    Parameters
    ----------
    api_key : str, optional
        Sent as ``Authorization: Bearer <api_key>`` when the service requires keys.
    timeout : float
        Seconds any single request may take (a long :meth:`wait` polls, so it is not bound by this).
    """

    def __init__(self, base_url: str, api_key: str | None = None, timeout: float = 30.0):
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        response = self._http.request(method, path, **kwargs)
        if response.is_error:
            raise DseError.from_response(response)
        return response

    def _json(self, method: str, path: str, **kwargs: Any) -> dict[str, Any]:
        return self._request(method, path, **kwargs).json()

    # Designs

    def submit(self, problem_document: Document, idempotency_key: str | None = None) -> dict[str, Any]:
        """Queue a design of the problem document (a dict as in the README, or a ``ProblemDocument``).

        With ``idempotency_key``, a retry of the same submission returns the same design.
        Returns the design as ``GET /designs/{id}`` does; its ``id`` names it from then on.
        """
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._json("POST", "/designs", json=_document(problem_document), headers=headers)

    def status(self, design_id: int) -> dict[str, Any]:
        """``status``, ``outcome`` once succeeded, the latest ``progress``, ``message`` and ``error``."""
        return self._json("GET", f"/designs/{design_id}")

    def wait(
        self,
        design_id: int,
        poll: float = 0.5,
        timeout: float | None = None,
        on_progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """Poll until the design has finished (succeeded, failed or cancelled) and return it.

        ``on_progress`` is called once with every history row (``index``, ``objective``,
        ``complementarity_gap``, ``spectral_radius``, …) of the design's current attempt, in
        order, including rows recorded between two polls. When the design is run again
        (attempt 2, …) its new rows follow from index 0.

        Raises
        ------
        TimeoutError
            When ``timeout`` seconds pass first; the design keeps running on the server.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        reported = (0, -1)  # (attempt, last index passed to on_progress)
        while True:
            design = self.status(design_id)
            if on_progress is not None:
                reported = self._report(design, reported, on_progress)
            if Status(design["status"]).is_final():
                return design
            if deadline is not None and time.monotonic() >= deadline:
                raise TimeoutError(
                    f"design {design_id} is still {design['status']} after {timeout:g} s; it keeps running on"
                    " the server (cancel it with cancel())"
                )
            time.sleep(poll if deadline is None else max(0.0, min(poll, deadline - time.monotonic())))

    def _report(
        self, design: dict[str, Any], reported: tuple[int, int], on_progress: Callable[[dict[str, Any]], None]
    ) -> tuple[int, int]:
        attempt, last = reported
        if design["attempt"] != attempt:
            attempt, last = design["attempt"], -1
        progress = design.get("progress")
        if progress is None or progress["index"] <= last:
            return attempt, last
        history = self.history(design["id"])
        if history["attempt"] != attempt:  # the design was run again between the two requests
            return attempt, last
        for row in history["iterations"]:
            if row["index"] > last:
                on_progress(row)
                last = row["index"]
        return attempt, last

    def cancel(self, design_id: int) -> dict[str, Any]:
        """Cancel a design: a queued one at once, a running one at its next iteration."""
        return self._json("POST", f"/designs/{design_id}/cancel")

    def designs(
        self, status: str | None = None, outcome: str | None = None, limit: int = 20, offset: int = 0
    ) -> dict[str, Any]:
        """A page of designs, newest first: ``items``, ``total``, ``limit``, ``offset``."""
        params = _given(status=status, outcome=outcome, limit=limit, offset=offset)
        return self._json("GET", "/designs", params=params)

    def problem(self, design_id: int) -> dict[str, Any]:
        """The problem document as validated and stored: defaults filled in, numbers as floats."""
        return self._json("GET", f"/designs/{design_id}/problem")

    def result(self, design_id: int) -> dict[str, Any]:
        """RESULT.json of the design: what ``dse design`` writes (outcome, history, verification, gains, …)."""
        return self._json("GET", f"/designs/{design_id}/result")

    # Studies

    def submit_study(self, body: Mapping[str, Any], idempotency_key: str | None = None) -> dict[str, Any]:
        """Queue a study (``{"problem", "changes", "objective"}``): one design per candidate change."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._json("POST", "/studies", json=dict(body), headers=headers)

    def study(self, study_id: int) -> dict[str, Any]:
        """The study document: status, progress, ranked results so far, best, summary."""
        return self._json("GET", f"/studies/{study_id}")

    def cancel_study(self, study_id: int) -> dict[str, Any]:
        return self._json("POST", f"/studies/{study_id}/cancel")

    # Results

    @overload
    def gains(self, design_id: int, format: Literal["json"] = "json") -> dict[str, Any]: ...

    @overload
    def gains(self, design_id: int, format: Literal["npz", "mat"]) -> bytes: ...

    def gains(self, design_id: int, format: GainsFormat = "json") -> dict[str, Any] | bytes:
        """The verified gains: a dict (``W``, ``L``, ``M``, ``verification``) for ``json``, the
        file's bytes for ``npz`` (``numpy.load``) and ``mat`` (``scipy.io.loadmat``, MATLAB's ``load``).
        409 (as :class:`DseError`) until the design has succeeded as feasible."""
        if format == "json":
            return self._json("GET", f"/designs/{design_id}/gains")
        return self._request("GET", f"/designs/{design_id}/gains", params={"format": format}).content

    def history(self, design_id: int) -> dict[str, Any]:
        """The convergence history of the current attempt: ``iterations``, one row per SDP, by ``index``."""
        return self._json("GET", f"/designs/{design_id}/history")

    def simulate(
        self,
        design_id: int,
        steps: int,
        seed: int | None = 0,
        x0: Sequence[float] | None = None,
        xhat0: Sequence[float] | Sequence[Sequence[float]] | None = None,
        inputs: Sequence[float] | Sequence[Sequence[float]] | None = None,
        trajectories: bool = False,
    ) -> dict[str, Any]:
        """Simulate the design's observers for t = 0..steps: ``error_norms`` per node (and, with
        ``trajectories``, x(t) and x̂_i(t)). Initial states are drawn with ``seed`` unless given."""
        body: dict[str, Any] = {"steps": steps, "seed": seed, "trajectories": trajectories}
        given = {"x0": x0, "xhat0": xhat0, "input": inputs}
        body.update({name: _listed(value) for name, value in given.items() if value is not None})
        return self._json("POST", f"/designs/{design_id}/simulations", json=body)

    def convergence_plot(
        self, design_id: int, format: ImageFormat = "png", width: int | None = None, height: int | None = None
    ) -> bytes:
        """The design's history (ρ(S), each row's objective, ‖Q_kP_k − I‖ of CCL steps) as PNG or SVG bytes
        (the server's default size unless ``width`` and ``height`` in pixels are given)."""
        params = _given(width=width, height=height)
        return self._request("GET", f"/designs/{design_id}/plots/convergence.{format}", params=params).content

    def error_plot(
        self,
        design_id: int,
        steps: int = 50,
        seed: int = 0,
        format: ImageFormat = "png",
        width: int | None = None,
        height: int | None = None,
    ) -> bytes:
        """The error norm of every node over t = 0..steps (the paper's Fig. 3), as PNG or SVG bytes."""
        params = _given(steps=steps, seed=seed, width=width, height=height)
        return self._request("GET", f"/designs/{design_id}/plots/errors.{format}", params=params).content

    # Analysis

    def analyze(self, problem_document: Document) -> dict[str, Any]:
        """The paper's assumptions for the problem (detectability, graph) with ``findings``, at once."""
        return self._json("POST", "/analyses", json=_document(problem_document))


def _document(document: Document) -> dict[str, Any]:
    if isinstance(document, BaseModel):
        return document.model_dump(mode="json")
    return dict(document)


def _given(**params: Any) -> dict[str, Any]:
    return {name: value for name, value in params.items() if value is not None}


def _listed(value: Any) -> Any:
    """numpy arrays (anything with ``tolist``) as nested lists, so that they serialise as JSON."""
    return value.tolist() if hasattr(value, "tolist") else value
