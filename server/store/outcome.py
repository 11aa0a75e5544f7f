"""A finished job's outcome: what it came to, beside its status (issue 14).

A job's ``status`` says how the job ran: an optimisation that found no feasible cycle still ran to
its end, so it is ``succeeded``, and clients (``cell_client``'s terminal set, the dashboard, scripts)
rely on that. ``outcome`` says what it came to: for an optimisation the result's status (the core's
:class:`~thermopt_core.optimize.results.OptimisationStatus` values: ``converged``, ``budget``,
``cancelled``, ``infeasible``), whether there is an answer to run, and a short message; for the
other kinds what fits (``identified``, ``monitored``), and for a job that failed, was cancelled
before any result or interrupted, that. ``None`` while the job is queued or running.

It is computed when the job finishes (:func:`outcome_of`, kept in the ``jobs.outcome`` column so
lists need not read results) and, for a job ended by a store transition that has no result (a
queued job cancelled, a worker dying too often), from its status and error (:func:`public_outcome`).
"""

from __future__ import annotations

import json
import math
from typing import Any

from thermopt_core.optimize.results import OptimisationStatus

from .thermal_models import DEFAULT_MIN_R2

__all__ = ["outcome_of", "public_outcome"]

_TERMINAL = frozenset({"succeeded", "failed", "cancelled", "interrupted"})

# Each result status of the core: (an answer to run?, a short message). Every member has one.
_OPTIMISATION: dict[OptimisationStatus, tuple[bool, str]] = {
    OptimisationStatus.CONVERGED: (True, "finished: converged to a feasible answer"),
    OptimisationStatus.BUDGET: (
        True,
        "finished: the cycle budget ran out; the best feasible answer so far stands",
    ),
    OptimisationStatus.CANCELLED: (True, "cancelled: the best feasible answer so far stands"),
    OptimisationStatus.INFEASIBLE: (False, "finished — no feasible answer"),
    OptimisationStatus.RUNNING: (False, "stopped while still running"),
}
if set(_OPTIMISATION) != set(OptimisationStatus):  # pragma: no cover - a status added to the core
    raise ImportError(f"outcome: no message for {set(OptimisationStatus) - set(_OPTIMISATION)}")

_MESSAGE_LIMIT = 300  # an error's text is in ``error``; the outcome repeats its start


def _short(text: str | None, default: str) -> str:
    text = (text or "").strip() or default
    return text if len(text) <= _MESSAGE_LIMIT else text[: _MESSAGE_LIMIT - 1] + "…"


def _optimisation(result: dict[str, Any]) -> dict[str, Any]:
    try:
        status = OptimisationStatus(result.get("status"))
    except ValueError:  # a result of another version: say what it says
        value = str(result.get("status"))
        return {"value": value, "answer": False, "message": _short(result.get("status_message"), value)}
    answer, message = _OPTIMISATION[status]
    if status is OptimisationStatus.CANCELLED and result.get("best_cycle") is None:
        answer, message = False, "cancelled before any feasible cycle: no answer"
    if answer and result.get("answer_source") == "uniform" and result.get("problem") != "uniform":
        if result.get("method_ran") is False:  # (the method's stage had nothing to do: the stop reason)
            message += " (the uniform derating's settings: the method's own stage did not run)"
        else:
            message += " (the uniform derating's settings: the method found nothing faster)"
    return {"value": status.value, "answer": answer, "message": message}


def _identification(result: dict[str, Any]) -> dict[str, Any]:
    message = f"identified {result.get('name')} v{result.get('version')} from {result.get('runs')} runs"
    r2 = result.get("r2") or []
    poor = [
        (i, r)
        for i, r in enumerate(r2)
        if not isinstance(r, int | float) or not math.isfinite(r) or r < DEFAULT_MIN_R2
    ]
    if poor:
        i, r = min(poor, key=lambda p: p[1] if isinstance(p[1], int | float) and math.isfinite(p[1]) else -1)
        shown = f"{r:.3f}" if isinstance(r, int | float) and math.isfinite(r) else "undefined"
        message += (
            f"; R² {shown} at point {i + 1}, below {DEFAULT_MIN_R2:g}: no job takes this model by default"
        )
    return {"value": "identified", "answer": True, "message": message}


def _monitor(result: dict[str, Any]) -> dict[str, Any]:
    alarms = len(result.get("alarms") or [])
    message = f"{result.get('hours', 0):g} h monitored, {alarms} alarm{'s' if alarms != 1 else ''}"
    return {"value": "monitored", "answer": True, "message": message}


def outcome_of(
    kind: str, status: str, result: dict[str, Any] | None, error: str | None = None, reason: str | None = None
) -> dict[str, Any] | None:
    """``{value, answer, message}`` of a job that ended with ``status``; None before it ends."""
    if status not in _TERMINAL:
        return None
    if kind == "optimisation" and result is not None and status in ("succeeded", "cancelled"):
        return _optimisation(result)
    if status == "succeeded" and result is not None:
        if kind == "identification":
            return _identification(result)
        if kind == "monitor":
            return _monitor(result)
    if status == "cancelled":
        if kind == "monitor" and result is not None:
            out = _monitor(result)
            return out | {"value": "cancelled", "message": "cancelled after " + out["message"]}
        return {"value": "cancelled", "answer": False, "message": "cancelled before any result"}
    if status == "failed":
        return {"value": "failed", "answer": False, "message": _short(error or reason, "failed")}
    if status == "interrupted":
        return {"value": "interrupted", "answer": False, "message": _short(error or reason, "interrupted")}
    return {"value": status, "answer": result is not None, "message": _short(reason, status)}


def public_outcome(row: dict[str, Any]) -> dict[str, Any] | None:
    """The outcome of a jobs row (its ``outcome`` column, else from its status and error)."""
    stored = row.get("outcome")
    if stored:
        return json.loads(stored) if isinstance(stored, str) else stored
    result = row.get("result")
    return outcome_of(
        row["kind"], row["status"], result if isinstance(result, dict) else None, row.get("error")
    )
