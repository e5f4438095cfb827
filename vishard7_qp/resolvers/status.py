"""What a tick's result says about how it was settled: the :class:`Status` of every
resolver, from the most ordinary to the most severe."""

from __future__ import annotations

from enum import Enum

__all__ = ["Status", "status_of", "DETAIL", "detail", "gave_way_text"]


class Status(str, Enum):
    """How a tick was settled; ``StepResult.detail`` says the rest in words, and
    ``StepResult.gave_way`` names the levels of the priority order that gave way.

    A ``str`` enum: ``Status.RELAXED == "relaxed"``, so logs and the bridge carry it as
    text.
    """

    #: The task exact, every row and bound met (the hard problem solved).
    SOLVED = "solved"
    #: The pseudoinverse damped near a rank loss (DLS); the task is near, not exact.
    DAMPED = "damped"
    #: The task scaled or relaxed by the priority order (docs/formulation.md §6).
    RELAXED = "relaxed"
    #: No solve was accepted: the safe fallback q̇ was returned.
    FALLBACK = "fallback"

    def __str__(self) -> str:
        return self.value


def status_of(damped: bool, relaxed: bool, fallback: bool) -> Status:
    """The status of a tick's flags: the most severe one."""
    if fallback:
        return Status.FALLBACK
    if relaxed:
        return Status.RELAXED
    return Status.DAMPED if damped else Status.SOLVED


#: Every detail text of a tick (``StepResult.detail``), in one table: which solve settled
#: it, the active row, the levels that gave way. Fields in braces.
DETAIL = {
    "gp": "solved",  # gradient projection, undamped
    "solved": "solved (nullspace)",  # the structural solve, no row or bound active
    "solved active": "solved (nullspace, active: {row})",
    "solved after": "solved (nullspace, {why})",  # the kernel's solve after a backend's failure
    "after backend": "after {backend}: {status}",
    "scaled": "{kind} (scaled task{gave})",  # the priority order: kind "relaxed" or "damped"
    "gave way": "; gave way: {levels}",
    "damped": "damped",  # damped least squares met every row
    "least squares": "damped (least squares)",  # even the damped system was singular
    "soft damped": "damped ({solver})",  # the soft task on a damped tick: the solver's status
    "soft relaxed": "relaxed ({why})",  # the soft task: why the hard one was not solved
    "fallback": "fallback ({why}; relaxed: {solver})",
}


def detail(key: str, **fields: object) -> str:
    """The text ``DETAIL[key]`` with its fields filled in."""
    return DETAIL[key].format(**fields)


def gave_way_text(levels: tuple[str, ...]) -> str:
    """The tail naming the levels that gave way ("" when none did)."""
    return detail("gave way", levels=", ".join(levels)) if levels else ""
