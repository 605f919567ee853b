"""Systems shared by the simulation tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from solver import spec
from solver.model import Cut, CutLaw, MillingSystem, ModalSet, Tool

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"


def rpm(n: float) -> float:
    """[rpm] -> [rad/s]."""
    return n * 2 * np.pi / 60


def modes(*rows) -> ModalSet:
    """Modes from (freq_hz, zeta, k, direction 3-vector) rows."""
    if not rows:
        return ModalSet.concatenate()
    return ModalSet(
        omega_n=np.array([2 * np.pi * r[0] for r in rows]),
        zeta=np.array([r[1] for r in rows]),
        stiffness=np.array([r[2] for r in rows]),
        direction=np.array([r[3] for r in rows], dtype=float),
    )


def benchmark_system(radial_ratio: float = 0.05, machine: ModalSet | None = None) -> MillingSystem:
    """The classic single-mode benchmark (Insperger & Stepan; tests/reference/data/README.md)."""
    if machine is None:
        machine = modes((922.0, 0.011, 1340049.6, (1, 0, 0)))
    return MillingSystem(
        tool=Tool(diameter=0.02, flutes=2, helix=0.0, pitch=np.full(2, np.pi)),
        law=CutLaw(K_t=6e8, K_r=2e8),
        machine=machine,
        workpiece=None,
        cut=Cut(radial_depth=radial_ratio * 0.02, feed_per_tooth=1e-4, down_milling=True),
    )


def example_request(name: str) -> spec.SimulationRequest:
    """A shipped example request."""
    return spec.SimulationRequest.model_validate(json.loads((EXAMPLES / f"{name}.json").read_text()))
