"""Synthetic campaigns with a concealed effect, to prove that a diagnosis finds it.

The truth is a :class:`~.likelihood.ModelState` (the nominal model with an effect the campaign's
nominal model lacks: a workpiece mode on one variant, a temperature law, ...). Each cut's label is
drawn from the truth's zero-order limit with a logistic margin (labels near the limit are noisy,
as they are in a shop); a chatter cut records the truth's chatter frequency at its speed with a
relative scatter; stable cuts may carry force recordings of the truth's force law, framed by idle
time with amplifier offset, drift and noise, so that they go through the same steady-window and
baseline steps as a measured one.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from .. import spec
from ..io.campaign import CampaignData
from ..io.models import Campaign, CutEntry, NominalModel, SignalsEntry
from ..io.signals import Recording
from ..identify.coefficients import rigid_cut_forces
from .likelihood import ModelState, Predictor
from .observations import CutObservation, cut_geometry


@dataclass(frozen=True)
class PlannedCut:
    """A cut to make (edge units); ``forces`` records force signals if the cut comes out stable."""

    id: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    workpiece: str = "block"
    temperature_degc: float = 25.0
    feed_per_tooth_mm: float | None = None
    forces: bool = False


def grid_cuts(speeds_rpm, depths_mm, workpiece: str = "block", temperature_degc: float = 25.0,
              prefix: str = "c") -> list[PlannedCut]:
    """Every speed at every depth, ids ``{prefix}{n:03d}``."""
    out = []
    for s in speeds_rpm:
        for a in depths_mm:
            out.append(PlannedCut(f"{prefix}{len(out):03d}", float(s), float(a), workpiece, temperature_degc))
    return out


def make_campaign(nominal: NominalModel, truth: ModelState, cuts: list[PlannedCut], workpieces: dict[str, dict],
                  margin: float = 0.05, freq_scatter: float = 0.01, force_noise_n: float = 1.0,
                  sample_rate_hz: float = 20000.0, revolutions: int = 40, seed: int = 0,
                  title: str = "synthetic diagnosis campaign") -> CampaignData:
    """A campaign whose nominal model is ``nominal`` and whose cuts behave as ``truth``.

    Parameters
    ----------
    nominal : NominalModel
        What the campaign believes.
    truth : ModelState
        What the cuts obey.
    cuts : list of PlannedCut
    workpieces : dict
        Workpiece variants (name -> description fields).
    margin : float
        Logistic margin of the drawn labels (relative depth) [-].
    freq_scatter : float
        Relative standard deviation of the recorded chatter frequencies [-].
    force_noise_n : float
        White noise of the force recordings [N].
    sample_rate_hz, revolutions : recording of force cuts.
    seed : int

    Returns
    -------
    CampaignData
    """
    rng = np.random.default_rng(seed)
    obs = []
    for i, pc in enumerate(cuts):
        op = nominal.operation.model_copy(update={"workpiece_temperature_degc": pc.temperature_degc,
                                                  **({"feed_per_tooth_mm": pc.feed_per_tooth_mm}
                                                     if pc.feed_per_tooth_mm else {})})
        obs.append(CutObservation(
            id=pc.id, index=i, spindle_speed=pc.spindle_speed_rpm * 2 * np.pi / 60, rpm=pc.spindle_speed_rpm,
            depth=pc.axial_depth_mm * 1e-3, operation=op, variant=pc.workpiece, label=None,
            chatter_freq=float("nan"), mean_force=np.full(3, np.nan), recorded_label=None, sims_ratio=float("nan"),
        ))
    deepest = max(o.depth for o in obs)
    pred = Predictor(obs, max(10e-3, 4 * deepest)).predict(truth)
    doc = truth.system
    cutting = doc["cutting"]
    K = np.array([cutting["kt_n_per_mm2"] * 1e6, cutting["kr_n_per_mm2"] * 1e6, cutting["ka_n_per_mm2"] * 1e6,
                  cutting["kte_n_per_mm"] * 1e3, cutting["kre_n_per_mm"] * 1e3, cutting["kae_n_per_mm"] * 1e3])
    law = cutting.get("temperature_law")
    flutes, diameter = doc["tool"]["flutes"], doc["tool"]["diameter_mm"] * 1e-3
    entries, recordings = [], {}
    for pc, o, lim, fc in zip(cuts, obs, pred.limit, pred.chatter_freq):
        p = 1.0 / (1.0 + np.exp(-np.log(o.depth / lim) / margin))
        chatter = bool(rng.random() < p)
        freq = None
        if chatter and np.isfinite(fc):
            freq = float(fc * (1 + freq_scatter * rng.standard_normal()))
        signals = None
        if pc.forces and not chatter:
            spindle = pc.spindle_speed_rpm / 60.0
            n_cut = int(round(revolutions * sample_rate_hz / spindle))
            n_idle = int(round(6 * sample_rate_hz / spindle))
            n = n_cut + 2 * n_idle
            t = np.arange(n) / sample_rate_hz
            fz, entry, exit_ = cut_geometry(o, diameter)
            T = o.operation.workpiece_temperature_degc
            fac = 1.0 if law is None else (law["scale_c_per_degc"] * T) ** (-law["exponent_b"])
            F = rigid_cut_forces(t, spindle, flutes, o.depth, fz, entry, exit_, K * fac)
            on = (np.arange(n) >= n_idle) & (np.arange(n) < n_idle + n_cut)
            F *= on
            channels = {}
            for q, name in enumerate(("Fx_N", "Fy_N", "Fz_N")):
                drift = 5.0 * rng.uniform(-1, 1) + 20.0 * rng.uniform(-1, 1) * t
                channels[name] = F[q] + drift + force_noise_n * rng.standard_normal(n)
            recordings[pc.id] = Recording(sample_rate=sample_rate_hz, channels=channels)
            signals = SignalsEntry(file=f"cuts/{pc.id}.csv", sample_rate_hz=sample_rate_hz)
        entries.append(CutEntry(
            id=pc.id, spindle_speed_rpm=pc.spindle_speed_rpm, axial_depth_mm=pc.axial_depth_mm,
            feed_per_tooth_mm=pc.feed_per_tooth_mm, workpiece=pc.workpiece,
            workpiece_temperature_degc=pc.temperature_degc, signals=signals,
            label="chatter" if chatter else "stable", chatter_frequency_hz=freq,
        ))
    camp = Campaign(title=title, model=nominal, workpieces=copy.deepcopy(workpieces), cuts=entries)
    return CampaignData(campaign=camp, recordings=recordings)


def nominal_model(system: dict, operation: dict) -> NominalModel:
    """A nominal model from plain documents."""
    return NominalModel(system=spec.System.model_validate(system), operation=spec.Operation.model_validate(operation))


def simulated_campaign(nominal: NominalModel, truth: ModelState, cuts: list[PlannedCut], workpieces: dict[str, dict],
                       revolutions: int = 60, sample_rate_hz: float = 20000.0, noise_n: float = 0.5, seed: int = 0,
                       title: str = "simulated diagnosis campaign", sensor=None) -> CampaignData:
    """A campaign whose every cut carries force signals simulated in the time domain from ``truth``.

    Each cut is simulated with :func:`~solver.simulate.simulate_cut` (the seed paper's
    section 3 model) and framed as a dynamometer recording
    (:func:`~solver.identify.synthetic.recording_from_simulation`); the labels are left
    to the classifier (``label`` null), as for a campaign nobody labelled by hand. ``sensor``
    (a :class:`~solver.simulate.SensorModel`) records the forces through a dynamometer
    resonance.
    """
    from ..identify.synthetic import recording_from_simulation
    from ..simulate import simulate_cut

    entries, recordings = [], {}
    for i, pc in enumerate(cuts):
        op = nominal.operation.model_copy(update={"workpiece_temperature_degc": pc.temperature_degc,
                                                  **({"feed_per_tooth_mm": pc.feed_per_tooth_mm}
                                                     if pc.feed_per_tooth_mm else {})})
        si = spec.system_to_si(spec.System.model_validate(truth.system_doc(pc.workpiece)), op)
        res = simulate_cut(si, pc.spindle_speed_rpm * 2 * np.pi / 60, pc.axial_depth_mm * 1e-3,
                           revolutions=revolutions, sample_rate=sample_rate_hz, surface="angular", sensor=sensor)
        recordings[pc.id] = recording_from_simulation(res, noise_n=noise_n, seed=seed + i)
        entries.append(CutEntry(
            id=pc.id, spindle_speed_rpm=pc.spindle_speed_rpm, axial_depth_mm=pc.axial_depth_mm,
            feed_per_tooth_mm=pc.feed_per_tooth_mm, workpiece=pc.workpiece,
            workpiece_temperature_degc=pc.temperature_degc,
            signals=SignalsEntry(file=f"cuts/{pc.id}.csv", sample_rate_hz=sample_rate_hz),
        ))
    camp = Campaign(title=title, model=nominal, workpieces=copy.deepcopy(workpieces), cuts=entries)
    return CampaignData(campaign=camp, recordings=recordings)
