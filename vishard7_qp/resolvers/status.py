"""What a tick's result says about how it was settled: the :class:`Status` of every
resolver, from the most ordinary to the most severe."""

from __future__ import annotations

from enum import Enum

__all__ = ["Status", "status_of"]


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
