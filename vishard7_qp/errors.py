"""Exceptions of vishard7_qp: one root, subclasses that carry the offending value.

Every error raised on purpose by this package derives from :class:`Vishard7QPError`.
Errors about values a caller passed in also derive from :class:`ValueError`, so code
that already catches ``ValueError`` keeps working.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "Vishard7QPError",
    "ConfigError",
    "ConfigFileError",
    "InputError",
    "UnknownSolverError",
    "UnknownNameError",
    "ModelError",
    "OptionError",
    "ConcurrentUseError",
]


class Vishard7QPError(Exception):
    """Root of every exception raised by vishard7_qp."""


class ConfigError(Vishard7QPError, ValueError):
    """A configuration value is unknown, of the wrong type or impossible.

    Attributes:
        key: Dotted name of the offending key, e.g. ``"criteria.dist_min"``.
        allowed: Human-readable description of what is allowed.
    """

    def __init__(self, key: str, problem: str, allowed: str | None = None) -> None:
        self.key = key
        self.allowed = allowed
        message = f"config key '{key}': {problem}"
        if allowed:
            message += f" (allowed: {allowed})"
        super().__init__(message)


class ConfigFileError(ConfigError):
    """A configuration file that cannot be read as TOML (missing, a directory,
    unreadable, binary, malformed).

    Attributes:
        path: The file's path.
    """

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.key = "<file>"
        self.allowed = "a readable UTF-8 TOML file"
        Exception.__init__(self, f"config file '{self.path}': {problem}")


class UnknownSolverError(ConfigError):
    """A QP backend name that is not known or not installed.

    Attributes:
        solver: The name asked for.
        available: The names that would have been accepted.
    """

    def __init__(self, solver: str, available: Iterable[str], key: str = "resolver.solver") -> None:
        self.solver = solver
        self.available = tuple(available)
        super().__init__(
            key,
            f"unknown or unavailable QP solver {solver!r}",
            ", ".join(repr(s) for s in self.available),
        )


class InputError(Vishard7QPError, ValueError):
    """An array passed to the library has the wrong shape or non-finite entries.

    Attributes:
        name: Name of the argument, e.g. ``"q"`` or ``"twist"``.
    """

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        super().__init__(f"{name}: {problem}")


class UnknownNameError(Vishard7QPError, ValueError):
    """A name (scenario, resolver kind, frame, ...) that does not exist.

    Attributes:
        what: What kind of name it is, e.g. ``"scenario"``.
        name: The name asked for.
        choices: The names that exist.
    """

    def __init__(self, what: str, name: str, choices: Iterable[str]) -> None:
        self.what = what
        self.name = name
        self.choices = tuple(choices)
        super().__init__(
            f"unknown {what} {name!r} (choose one of: {', '.join(self.choices)})"
        )


class ModelError(Vishard7QPError, ValueError):
    """A robot model that the library cannot work with (e.g. nq != nv)."""


class OptionError(Vishard7QPError, ValueError):
    """A command-line option with a value that cannot be used (e.g. an ``--out`` that
    is a file or not writable).

    Attributes:
        option: The option, e.g. ``"--out"``.
    """

    def __init__(self, option: str, problem: str) -> None:
        self.option = option
        super().__init__(f"option {option}: {problem}")


class ConcurrentUseError(Vishard7QPError, RuntimeError):
    """A resolver called from a second thread while a step of it is still running.

    A resolver keeps per-tick state (the last q̇ for the per-tick bound, the obstacle
    states, its kinematic data): one resolver serves one control loop. Make one resolver
    per thread (they may share the robot).
    """
