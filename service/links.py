"""Where each resource is: the paths of a design, a study and a webhook endpoint, built in one place.

The API's answers (``links``, ``Location``) and the webhook messages (whose bodies are fixed when the
event happens) name the same paths. Stdlib only.
"""

from __future__ import annotations


def design_path(design_id: int) -> str:
    return f"/designs/{design_id}"


def design_links(design_id: int) -> dict[str, str]:
    """Everything about a design, each a path of this API (the fields of :class:`service.schemas.designs.Links`)."""
    base = design_path(design_id)
    return {
        "self": base,
        **{name: f"{base}/{name}" for name in ("problem", "result", "gains")},
        "gains_npz": f"{base}/gains?format=npz",
        "gains_mat": f"{base}/gains?format=mat",
        **{name: f"{base}/{name}" for name in ("history", "events")},
        "convergence_plot": f"{base}/plots/convergence.png",
        "errors_plot": f"{base}/plots/errors.png",
        **{name: f"{base}/{name}" for name in ("cancel", "simulations", "comparisons")},
    }


def study_path(study_id: int) -> str:
    return f"/studies/{study_id}"


def study_links(study_id: int) -> dict[str, str]:
    base = study_path(study_id)
    return {
        "self": base,
        "cancel": f"{base}/cancel",
        "ranking": f"{base}/plots/ranking.png",
        "events": f"{base}/events",
    }


def webhook_path(endpoint_id: int) -> str:
    return f"/webhooks/{endpoint_id}"


def webhook_links(endpoint_id: int) -> dict[str, str]:
    base = webhook_path(endpoint_id)
    return {"self": base, "deliveries": f"{base}/deliveries"}
