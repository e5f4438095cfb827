"""Stored regression cases: (scenario, start posture) pairs found by the benchmarks'
random streams, kept as data so that a test runs its case without replaying the stream
(and without depending on the generator staying the same)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from vishard7_qp.scenarios import Profile, Scenario

FILE = Path(__file__).resolve().parent / "fixtures" / "sweep_cases.json"
_PROFILES = ("yaw", "translation_profile", "shoulder_profile")


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def to_dict(scenario: Scenario, q0: np.ndarray) -> dict:
    return {"scenario": dataclasses.asdict(scenario), "q0": [float(v) for v in q0]}


def from_dict(data: dict) -> tuple[Scenario, np.ndarray]:
    fields = {k: (Profile(**v) if k in _PROFILES else _tuples(v)) for k, v in data["scenario"].items()}
    return Scenario(**fields), np.array(data["q0"], dtype=float)


def load(name: str) -> tuple[Scenario, np.ndarray]:
    """The stored case ``name`` (its scenario's name, e.g. "random_1420_free")."""
    cases = json.loads(FILE.read_text())
    return from_dict(cases[name])
