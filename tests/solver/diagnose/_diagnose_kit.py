"""Synthetic campaigns with one concealed effect, built on the seed paper's nominal model."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from solver.diagnose.likelihood import ModelState
from solver.diagnose.synthetic import PlannedCut, grid_cuts, make_campaign, nominal_model

SEED_CAMPAIGN = Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability"
SPEEDS = np.arange(15800.0, 19801.0, 400.0)  # the seed paper's speed range on a 400 rpm grid

#: the concealed workpiece mode (a thin T-bar, seed paper section 2.4): 400 Hz, soft, along y
WP_MODE = {"frequency_hz": 400.0, "damping_ratio": 0.03, "stiffness_n_per_m": 3.0e5, "direction": "y"}
B_TRUE = 0.25


def seed_model() -> dict:
    return json.loads((SEED_CAMPAIGN / "campaign.json").read_text())["model"]


def force_cuts() -> list[PlannedCut]:
    """Shallow stable cuts with force recordings at three feeds, three speeds and both
    temperatures (nine per temperature: fewer leave K_r loose by +-100 % against the force scatter
    of the recording chain, and the softening exponent by +-0.2)."""
    plan = [(rpm, t, fz) for rpm in (16200.0, 17000.0, 17800.0) for t in (25.0, 100.0) for fz in (0.1, 0.15, 0.2)]
    return [PlannedCut(f"f{i}", rpm, 0.5, "block", t, fz, forces=True) for i, (rpm, t, fz) in enumerate(plan)]


def workpiece_campaign(seed: int = 1):
    """Block and T-bar cuts; the truth has a 400 Hz mode on the T-bar the nominal model lacks."""
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    truth = ModelState(copy.deepcopy(m["system"]), {"T_bar": [dict(WP_MODE)]})
    depths = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0]
    cuts = grid_cuts(SPEEDS, depths, "block", prefix="b") + grid_cuts(SPEEDS, depths, "T_bar", prefix="t")
    workpieces = {"block": {"description": "block on the dynamometer"},
                  "T_bar": {"description": "T-shaped, thin vertical bar", "bar_height_mm": 140, "bar_width_mm": 10}}
    return make_campaign(nominal, truth, cuts, workpieces, seed=seed)


def temperature_campaign(seed: int = 2, forces: bool = True):
    """Cuts at 25 and 100 degC; the truth softens as (T/25)^-0.25, the nominal model not at all."""
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    system = copy.deepcopy(m["system"])
    system["cutting"]["temperature_law"] = {"scale_c_per_degc": 1 / 25.0, "exponent_b": B_TRUE}
    depths = np.arange(0.5, 3.51, 0.5)
    cuts = grid_cuts(SPEEDS, depths, "block", 25.0, "a") + grid_cuts(SPEEDS, depths, "block", 100.0, "h")
    if forces:
        cuts += force_cuts()
    return make_campaign(nominal, ModelState(system), cuts, {"block": {"description": "block"}}, seed=seed)


def null_campaign(seed: int = 3, forces: bool = True):
    """Nominal = truth, with an anisotropic machine, two temperatures and three feeds, so that
    temperature_softening, cross_coupling and edge_forces are all candidates (edge forces with
    ``forces`` only)."""
    m = seed_model()
    system = copy.deepcopy(m["system"])
    system["machine"]["modes"][1].update(frequency_hz=3100.0, stiffness_n_per_m=1.2e7)
    nominal = nominal_model(system, m["operation"])
    depths = np.arange(0.5, 3.01, 0.5)
    cuts = grid_cuts(SPEEDS, depths, "block", 25.0, "a") + grid_cuts(SPEEDS, depths, "block", 100.0, "h")
    if forces:
        cuts += force_cuts()
    return make_campaign(nominal, ModelState(copy.deepcopy(system)), cuts, {"block": {"description": "block"}},
                         seed=seed)
