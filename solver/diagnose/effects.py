"""The library of candidate effects: each a parametrised change of the nominal model.

A :class:`Candidate` is one effect with its seed (e.g. a workpiece mode seeded at a located
chatter frequency, in one direction): a parameter vector, bounds, starting points, and
``apply(state, theta)`` that returns the changed model. :func:`candidates` lists those that the
campaign can identify (a temperature law needs two temperatures, edge forces two feeds, ...),
with a note for each effect it cannot.

Effects and their parameters:

- ``temperature_softening``: exponent b of the seed paper's eq. (9), K(T) = K (c T)^(-b), with
  c = 1/T_ref fixed (T_ref the nominal operation temperature), as identification fits it;
- ``workpiece_mode``: a mode of the cuts' workpiece variant(s) at frequency f with stiffness k,
  damping ratio fixed at :data:`WORKPIECE_ZETA` (the labels fix the dynamic stiffness 2 k zeta
  that sets the limit; k and zeta apart they cannot), direction x or y; seeded at a located
  chatter frequency not near any model mode;
- ``cross_coupling``: the machine modes' directions turned about the tool axis by an angle
  (oblique principal directions couple x and y); identifiable only when the modes are not
  isotropic in the cutting plane;
- ``runout``: radial runout rho [um] of the cutter, fitted to the force amplitudes at the
  spindle harmonics between the tooth harmonics of stable cuts (:mod:`.spectrum`); the angle is
  kept (amplitudes do not fix it);
- ``sensor_dynamics``: a resonance (frequency, damping ratio; unit static gain) between the cut
  and the recording, fitted to the tooth-harmonic amplitudes of stable cuts against the rigid
  force model (a stable cut's tooth harmonics are the rigid cut's: a tooth-periodic vibration
  leaves the chip unchanged); it changes the recorded spectrum, not the cut or its limit;
- ``edge_forces``: edge coefficients K_te, K_re (they shift the mean forces, not the limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import spec
from ..identify.coefficients import mean_force_design
from .likelihood import Data, ModelState
from .locate import Finding
from .observations import CutObservation, cut_geometry

#: damping ratio of a fitted workpiece mode [-] (typical of a clamped aluminium part, seed paper
#: section 2.4; the labels identify only the product with the stiffness)
WORKPIECE_ZETA = 0.03
B_MAX = 2.0


@dataclass(frozen=True)
class Candidate:
    """One effect with its seed, ready for fitting.

    Parameters
    ----------
    effect : str
        Effect name (diagnosis vocabulary).
    seed : str
        What it was seeded from, in words.
    bounds : list of (float, float)
        Bounds of each parameter.
    starts : list of ndarray
        Starting points of the fit.
    apply : callable
        ``apply(state, theta) -> ModelState``.
    parameters : callable
        ``parameters(theta) -> dict`` for the report (edge units).
    discrete : int
        Discrete choices made besides the parameters (a mode direction), penalised as parameters.
    """

    effect: str
    seed: str
    bounds: list[tuple[float, float]]
    starts: list[np.ndarray]
    apply: Callable[[ModelState, np.ndarray], ModelState]
    parameters: Callable[[np.ndarray], dict]
    discrete: int = 0

    @property
    def n_params(self) -> int:
        return len(self.bounds)

    @property
    def penalised_params(self) -> int:
        """Parameters counted by the information criterion (a discrete choice counts as one)."""
        return self.n_params + self.discrete

    def clip(self, theta: np.ndarray) -> np.ndarray:
        lo, hi = np.array(self.bounds).T
        return np.clip(np.asarray(theta, dtype=float), lo, hi)


def candidates(obs: list[CutObservation], data: Data, findings: list[Finding], state: ModelState,
               reference_temperature: float, done: set[str], notes: list[str]) -> list[Candidate]:
    """Candidates the campaign can identify, given the current model ``state``.

    Parameters
    ----------
    obs, data : the observations.
    findings : located residual structure of the current model (seeds).
    state : ModelState
        The current model (nominal plus the effects already selected).
    reference_temperature : float
        T_ref of a fitted temperature law [degC].
    done : set of str
        Effects already selected (not offered again).
    notes : list of str
        Appended with why an effect is not a candidate (first call only: pass a fresh list later).
    """
    out: list[Candidate] = []
    informative = (data.y >= 0) | np.all(np.isfinite(data.force[:, :2]), axis=1)
    if "temperature_softening" not in done:
        temps = {o.operation.workpiece_temperature_degc for o, k in zip(obs, informative) if k}
        if len(temps) >= 2 and min(temps) > 0:
            out.append(_temperature(state, reference_temperature))
        else:
            notes.append("temperature_softening: needs observed cuts at two or more temperatures above 0 degC")
    if "workpiece_mode" not in done:
        seeds = [f for f in findings if f.kind == "frequency" and f.significant]
        all_variants = sorted({o.variant for o in obs})
        diameter = state.system["tool"]["diameter_mm"]
        # in a full slot the zero-order directional matrix has equal xx and yy terms, so a mode
        # along x and one along y predict the same: only y is tried (and no choice is penalised)
        slot = all(o.operation.radial_depth_mm >= diameter * (1 - 1e-9) for o in obs)
        for f in seeds:
            variants = list(f.variants) if f.variants else all_variants
            for direction in (("y",) if slot else ("y", "x")):
                out.append(_workpiece_mode(f.value, variants, direction, f.cuts, discrete=0 if slot else 1))
        if not seeds:
            notes.append("workpiece_mode: no chatter frequency away from the model's modes to seed it")
    if "cross_coupling" not in done:
        modes = state.system["machine"]["modes"]
        if _anisotropic(modes):
            out.append(_cross_coupling(state))
        else:
            notes.append("cross_coupling: the machine modes are isotropic in the cutting plane, so a turn "
                         "of their directions changes nothing")
    if "runout" not in done:
        tool = state.system["tool"]
        with_h = data.harmonics is not None and np.any(np.all(np.isfinite(data.harmonics[:, 0, :]), axis=1))
        if tool["flutes"] >= 2 and with_h:
            out.append(_runout(state))
        else:
            notes.append("runout: needs force signals of stable cuts of a cutter with two or more flutes")
    if "sensor_dynamics" not in done:
        n_tooth = 0 if data.tooth_harmonics is None else sum(t is not None for t in data.tooth_harmonics)
        if n_tooth >= 2:
            seeds = [f.value for f in findings if f.kind == "spectrum" and f.covariate == "sensor" and f.significant]
            out.append(_sensor(seeds[0] if seeds else None))
        else:
            notes.append("sensor_dynamics: needs force signals of two or more stable cuts")
    if "edge_forces" not in done:
        fm = np.all(np.isfinite(data.force[:, :2]), axis=1)
        feeds = {o.operation.feed_per_tooth_mm for o, k in zip(obs, fm) if k}
        if len(feeds) >= 2:
            out.append(_edge_forces(obs, data, state))
        else:
            notes.append("edge_forces: needs mean forces of stable cuts at two or more feeds")
    return out


def _temperature(state: ModelState, t_ref: float) -> Candidate:
    law = state.system["cutting"].get("temperature_law")
    c = law["scale_c_per_degc"] if law else 1.0 / t_ref

    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        s.system["cutting"]["temperature_law"] = {"scale_c_per_degc": c, "exponent_b": float(theta[0])}
        return s

    return Candidate(
        effect="temperature_softening", seed=f"cuts at several temperatures, T_ref = {1 / c:g} degC",
        bounds=[(0.0, B_MAX)], starts=[np.array([b]) for b in np.arange(0.0, 1.51, 0.1)], apply=apply,
        parameters=lambda th: {"exponent_b": float(th[0]), "scale_c_per_degc": c,
                               "reference_temperature_degc": 1 / c},
    )


def _workpiece_mode(f_chatter: float, variants: list[str], direction: str, cuts, discrete: int = 1) -> Candidate:
    def mode(theta) -> dict:
        return {"frequency_hz": float(theta[0] * f_chatter), "damping_ratio": WORKPIECE_ZETA,
                "stiffness_n_per_m": float(10 ** theta[1]), "direction": direction}

    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        for v in variants:
            s.variant_modes.setdefault(v, []).append(mode(theta))
        return s

    def parameters(theta) -> dict:
        m = mode(theta)
        return {**m, "dynamic_stiffness_n_per_m": 2 * m["stiffness_n_per_m"] * WORKPIECE_ZETA,
                "workpieces": list(variants), "seed_frequency_hz": f_chatter}

    # chatter sits above the natural frequency: a few per cent on high lobes, up to a third on
    # the lobe where the tooth frequency is below the mode (a low workpiece mode at high speed);
    # the stiffness is scanned from a thin clamped bar (1e5 N/m) to machine-like (3e8 N/m)
    # the largest peak of a recording may sit a tooth harmonic above the chatter family's
    # member near the mode, hence starts down to half the located frequency
    starts = [np.array([r, lk]) for r in (0.5, 0.65, 0.8, 0.95) for lk in np.arange(5.0, 8.51, 0.5)]
    return Candidate(
        effect="workpiece_mode", seed=f"chatter at {f_chatter:.0f} Hz on {len(cuts)} cuts, direction {direction}",
        bounds=[(0.4, 1.05), (4.0, 9.0)], starts=starts, apply=apply, parameters=parameters, discrete=discrete,
    )


def _direction(mode: dict) -> np.ndarray:
    """Unit 3-vector of a wire mode's direction."""
    return spec.Mode.model_validate(mode).direction_vector()


def _anisotropic(modes: list[dict]) -> bool:
    inplane = []
    for m in modes:
        v = _direction(m)
        if np.linalg.norm(v[:2]) > 1e-9:
            inplane.append((round(m["frequency_hz"], 6), round(m["damping_ratio"], 9),
                            round(m["stiffness_n_per_m"], 3), v))
    if not inplane:
        return False
    # isotropic: every mode has a partner of equal parameters at right angles in the plane
    for f, z, k, v in inplane:
        if not any((f, z, k) == (f2, z2, k2) and abs(float(v[:2] @ v2[:2])) < 1e-9 for f2, z2, k2, v2 in inplane):
            return True
    return False


def _cross_coupling(state: ModelState) -> Candidate:
    base = [dict(m) for m in state.system["machine"]["modes"]]

    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        a = math.radians(float(theta[0]))
        rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        modes = []
        for m in base:
            w = rot @ _direction(m)
            modes.append({**m, "direction": [float(c) for c in w / np.linalg.norm(w)]})
        s.system["machine"]["modes"] = modes
        return s

    return Candidate(
        effect="cross_coupling", seed="machine modes turned about the tool axis",
        bounds=[(-60.0, 60.0)], starts=[np.array([a]) for a in np.arange(-60.0, 60.1, 10.0)], apply=apply,
        parameters=lambda th: {"angle_deg": float(th[0])},
    )


def _runout(state: ModelState) -> Candidate:
    angle = float(state.system["tool"].get("runout_angle_deg", 0.0))

    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        s.system["tool"]["runout_um"] = float(theta[0])
        return s

    return Candidate(
        effect="runout", seed="force amplitudes at the spindle harmonics between the tooth harmonics",
        bounds=[(0.0, 100.0)], starts=[np.array([r]) for r in (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 80.0)],
        apply=apply,
        # amplitudes do not fix the angle: without a spindle reference only its offset between
        # flutes is seen, so the nominal angle is kept
        parameters=lambda th: {"runout_um": float(th[0]), "runout_angle_deg": angle},
    )


def _sensor(seed_hz: float | None) -> Candidate:
    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        s.sensor = {"resonance_hz": float(10 ** theta[0]), "damping_ratio": float(10 ** theta[1])}
        return s

    # seeded at a located amplification band, else scanned over the band of dynamometer and
    # fixture resonances (0.5-8 kHz)
    freqs = [seed_hz * r for r in (0.9, 1.0, 1.1)] if seed_hz else list(np.geomspace(500.0, 8000.0, 7))
    starts = [np.array([math.log10(f), math.log10(z)]) for f in freqs for z in (0.02, 0.05, 0.15)]
    return Candidate(
        effect="sensor_dynamics",
        seed=f"tooth harmonics amplified near {seed_hz:.0f} Hz" if seed_hz else "tooth-harmonic amplitudes",
        bounds=[(math.log10(200.0), math.log10(12000.0)), (math.log10(0.005), math.log10(0.7))],
        starts=starts, apply=apply,
        parameters=lambda th: {"resonance_hz": float(10 ** th[0]), "damping_ratio": float(10 ** th[1])},
    )


def _edge_forces(obs: list[CutObservation], data: Data, state: ModelState) -> Candidate:
    cutting = state.system["cutting"]
    diameter = state.system["tool"]["diameter_mm"] * 1e-3
    flutes = state.system["tool"]["flutes"]
    law = cutting.get("temperature_law")
    K = np.array([cutting["kt_n_per_mm2"] * 1e6, cutting["kr_n_per_mm2"] * 1e6, 0, 0, 0, 0])
    rows, rhs = [], []
    for o, f in zip(obs, data.force):
        if not o.has_force:
            continue
        fz, entry, exit_ = cut_geometry(o, diameter)
        T = o.operation.workpiece_temperature_degc
        fac = 1.0 if law is None or T <= 0 else (law["scale_c_per_degc"] * T) ** (-law["exponent_b"])
        D = mean_force_design(flutes, o.depth, fz, entry, exit_)[:2] * fac
        rows.append(D[:, 3:5])
        rhs.append(f[:2] - D @ K)
    # the edge coefficients enter the mean forces linearly: least squares gives the start
    ls = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0] * 1e-3
    start = np.clip(ls, 0.0, 500.0)

    def apply(s: ModelState, theta) -> ModelState:
        s = s.copy()
        s.system["cutting"]["kte_n_per_mm"] = float(theta[0])
        s.system["cutting"]["kre_n_per_mm"] = float(theta[1])
        return s

    return Candidate(
        effect="edge_forces", seed="mean forces of stable cuts at several feeds",
        bounds=[(0.0, 500.0), (0.0, 500.0)], starts=[start], apply=apply,
        parameters=lambda th: {"kte_n_per_mm": float(th[0]), "kre_n_per_mm": float(th[1])},
    )
