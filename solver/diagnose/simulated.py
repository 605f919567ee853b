"""Mismatch discovery by time-domain simulation of every recorded cut.

The campaign is first calibrated on what it measures: machine modes refitted from its tool-point
FRFs, K_t and K_r from the mean forces of its stable cuts at the reference temperature (edge
terms zero: adding them is the ``edge_forces`` hypothesis, a nested model that must earn its
place like any other). Every recorded cut is then simulated in the time domain with that model
(:func:`~solver.simulate.simulate_cut`) at its recorded sample rate and duration after a warm-up,
through a sensor chain (zero-phase anti-alias low-pass, white noise at the level estimated from
the recording itself), and the same features are taken from the recording and the simulation by
the same code (:mod:`.features`).

Each cut gives one vote, a robust log-likelihood of its recording under a model: its label
(soft, on the log of the simulated ratio criterion), its chatter frequency, its mean forces and
its harmonics (each term capped, the harmonics averaged within the cut, so that the samples of
one cut cannot outweigh the others). Each effect of the vocabulary has a model the simulator
runs, and a search steered by what the effect can change (mean forces against temperature or
feed; spindle harmonics; a transfer shaping every tooth harmonic; the limits and chatter
frequencies of one fixture, of the low speed band or of the whole campaign). An effect is
accepted only when the time-domain simulation with it lowers the BIC counted over cuts and the
cuts held out of its fit are predicted better.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from scipy import optimize
from scipy import signal as sps

from .. import spec
from ..dynamics.build import assemble_system
from ..dynamics.modal_fit import fit_modes
from ..errors import InvalidInputError
from ..identify.coefficients import mean_force_design
from ..io.campaign import CampaignData
from ..io.signals import Recording
from ..simulate import SensorModel, apply_sensor, simulate_cut
from .features import CHATTER_THRESHOLD, CutFeatures, cut_features
from .likelihood import with_workpiece_modes

log = logging.getLogger(__name__)

#: simulated time before the recorded window: the cut's entry ramp and the decay of its transient [s]
WARMUP_S = 0.15
#: and at least this many tooth periods: a recording is the end of a long cut, and a regenerative
#: transient grows or dies out per tooth period, so at low speeds 0.15 s is too short for a
#: marginal cut to show what it will do (at 1070 rpm and two flutes, 12 tooth periods: the entry's
#: transient of a stiff mode still dominates a workpiece mode's growing chatter) [-]
WARMUP_TEETH = 40
#: how long a recorded cut had run before its record is not in the campaign: the records after
#: these fractions of the warm-up (of max(WARMUP_S, WARMUP_TEETH tooth periods)) are taken from
#: the same simulation, and the campaign's likelihood is profiled over the warm-up, one for all
#: its cuts, under every model compared (a cut near its limit grows or decays slowly: its label
#: is that of the time it is read)
EARLY_WARMUP = (0.5,)
#: anti-alias low-pass of the simulated chain, as a fraction of the sample rate (a 20 kHz filter at 50 kHz)
ANTI_ALIAS = 0.4
#: soft label: P(chatter) = logistic(ln(ratio_sim / threshold) / LABEL_SCALE); the ratio of a cut
#: near its limit scatters by tens of per cent between recordings of the same cut
LABEL_SCALE = 0.3
#: smallest probability a label is given (a recording mislabelled by noise)
LABEL_FLOOR = 0.03
#: relative standard deviation of a chatter frequency between recording and simulation [-]
FREQ_SIGMA = 0.02
#: members of the chatter comb either side (f_c + k f_tooth, |k| <= this) that count as the same
#: chatter: which of them is the largest peak hops between two recordings of one cut, the deeper
#: the cut the more [-]
COMB_ORDERS = 2
#: or members within this fraction of the frequency, whichever are more: at low speeds the comb's
#: teeth are dense (36 Hz apart at 1070 rpm and two flutes), and the largest peak of a developed
#: chatter, the tool leaving the cut, wanders over a band as wide as two teeth span at high
#: speeds (+-1 kHz of 4 kHz at 15000 rpm) [-]
COMB_SPAN = 0.15
#: relative model error of a harmonic amplitude [-]
HARMONIC_FLOOR = 0.1
#: cap of each term, in standard deviations (a robust likelihood: one cut's outlier costs at most this)
CAP = 3.0
#: harmonics compared: up to this frequency and fraction of the sample rate
HARMONIC_MAX_HZ = 8000.0
#: BIC decrease required to select an effect (strong evidence, Kass & Raftery 1995)
BIC_EVIDENCE = 6.0
#: folds of the cross-validation
FOLDS = 5
#: effects whose BIC lies within this of the best cannot be told apart by the campaign
INCONCLUSIVE_BIC = 2.0


# ---------------------------------------------------------------------------------------------
# cuts and their simulation

@dataclass(frozen=True)
class Case:
    """A recorded cut: its plan, its recording's features, and what the simulation needs."""

    id: str
    index: int
    rpm: float
    depth: float
    operation: spec.Operation
    variant: str
    temperature: float
    sample_rate: float
    samples: int
    features: CutFeatures | None
    recorded_label: str | None
    recorded_freq: float
    #: offsets removed from the force channels where their zero was read off the recording
    #: (:mod:`solver.identify.baseline`); None: the recording keeps its amplifier's offset
    zero_offsets: tuple[float, ...] | None = None

    @property
    def label(self) -> str | None:
        return self.features.label if self.features is not None else self.recorded_label

    @property
    def chatter_freq(self) -> float:
        return self.features.chatter_freq if self.features is not None else self.recorded_freq

    @property
    def spindle_freq(self) -> float:
        return self.rpm / 60.0


@dataclass
class State:
    """A candidate model: a wire system per workpiece variant and a force-sensor transfer.

    Parameters
    ----------
    system : dict
        ``spec.System`` document of the campaign.
    variant_modes : dict
        Workpiece modes (``spec.Mode`` documents) added to the cuts of each variant.
    sensor : dict or None
        ``{"frequency_hz", "damping_ratio"}`` of a dynamometer resonance, None for an ideal sensor.
    """

    system: dict
    variant_modes: dict[str, list[dict]] = field(default_factory=dict)
    sensor: dict | None = None

    def copy(self) -> "State":
        return State(copy.deepcopy(self.system), copy.deepcopy(self.variant_modes), copy.deepcopy(self.sensor))

    def system_doc(self, variant: str) -> dict:
        return with_workpiece_modes(self.system, self.variant_modes.get(variant))


@dataclass(frozen=True)
class Task:
    system: dict
    operation: dict
    sensor: dict | None
    rpm: float
    depth: float
    sample_rate: float
    samples: int
    noise: tuple
    seed: int
    flutes: int
    orders: int
    spindle_forced: bool


def task_to_json(task: Task) -> dict:
    """``task`` as plain JSON data (its documents, numbers and strings), for a worker elsewhere."""
    doc = asdict(task)
    doc["noise"] = [float(v) for v in task.noise]
    return doc


def task_from_json(doc: dict) -> Task:
    """The :class:`Task` of :func:`task_to_json`'s ``doc``."""
    return Task(**{**doc, "noise": tuple(float(v) for v in doc["noise"])})


def _number(x: float) -> float | str:
    # JSON has no NaN or infinity: those travel as the strings float() reads back
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def _numbers(a: np.ndarray) -> list:
    return [_numbers(v) for v in a] if a.ndim > 1 else [_number(v) for v in a]


def features_to_json(f: CutFeatures | None) -> dict | None:
    """``f`` as plain JSON data: arrays as (nested) lists, a non-finite number as ``"nan"``,
    ``"inf"`` or ``"-inf"``; None stays None (a cut outside the simulator's domain)."""
    if f is None:
        return None
    return {"ratio": _number(f.ratio), "chatter": bool(f.chatter), "chatter_freq": _number(f.chatter_freq),
            "peak_freq": _number(f.peak_freq), "mean_force": _numbers(np.asarray(f.mean_force, dtype=float)),
            "harmonics": _numbers(np.asarray(f.harmonics, dtype=float)),
            "noise": _numbers(np.asarray(f.noise, dtype=float)), "revolutions": int(f.revolutions),
            "earlier": [features_to_json(e) for e in f.earlier]}


def _array(v: list) -> np.ndarray:
    return np.array([_array(x) if isinstance(x, list) else float(x) for x in v], dtype=float)


def features_from_json(doc: dict | None) -> CutFeatures | None:
    """The :class:`CutFeatures` of :func:`features_to_json`'s ``doc`` (None for None)."""
    if doc is None:
        return None
    return CutFeatures(ratio=float(doc["ratio"]), chatter=bool(doc["chatter"]),
                       chatter_freq=float(doc["chatter_freq"]), peak_freq=float(doc["peak_freq"]),
                       mean_force=_array(doc["mean_force"]), harmonics=_array(doc["harmonics"]),
                       noise=_array(doc["noise"]),
                       revolutions=int(doc["revolutions"]),
                       earlier=tuple(features_from_json(e) for e in doc.get("earlier") or ()))


def simulate_task(task: Task) -> CutFeatures | None:
    """Simulate one cut through the sensor chain and take its features (None if the model is
    outside the simulator's domain)."""
    try:
        system = spec.System.model_validate(task.system)
        op = spec.Operation.model_validate(task.operation)
        si = assemble_system(spec.system_to_si(system, op))
        record = task.samples / task.sample_rate
        warmup = max(WARMUP_S, WARMUP_TEETH * 60.0 / (task.rpm * task.flutes))
        revs = max(2, math.ceil((record + warmup) * task.rpm / 60.0))
        res = simulate_cut(si, task.rpm * 2 * math.pi / 60.0, task.depth, revolutions=revs,
                           sample_rate=task.sample_rate, surface="angular")
    except (InvalidInputError, ValueError) as exc:
        log.warning("simulation failed: %s", exc, extra={"rpm": task.rpm, "depth_m": task.depth})
        return None
    f = np.asarray(res.force_true[:, :2], dtype=float)
    if not np.all(np.isfinite(f)) or np.max(np.abs(f)) > 1e9:
        log.warning("simulation diverged", extra={"rpm": task.rpm, "depth_m": task.depth})
        return None
    if task.sensor is not None:
        f = apply_sensor(f, task.sample_rate, SensorModel(resonance=task.sensor["frequency_hz"],
                                                          damping_ratio=task.sensor["damping_ratio"]))
    if f.shape[0] > 64:
        sos = sps.butter(4, ANTI_ALIAS * 2, output="sos")
        f = sps.sosfiltfilt(sos, f, axis=0)
    n = min(task.samples, f.shape[0])
    noise = np.random.default_rng(task.seed).normal(0.0, 1.0, (n, 2)) * np.asarray(task.noise)[None, :]

    def features(stop: int) -> CutFeatures:
        return cut_features(f[stop - n: stop] + noise, task.sample_rate, task.rpm / 60.0, task.flutes,
                            task.orders, task.spindle_forced)

    last = features(f.shape[0])
    stops = [round(fraction * warmup * task.sample_rate) + n for fraction in EARLY_WARMUP]
    # a record that would end within the last one's final 5 % is the last one
    return dataclasses.replace(last, earlier=tuple(features(s) if s < f.shape[0] - n // 20 else last for s in stops))


def _init_worker() -> None:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"


#: maps a list of cut simulations to their features, in order (e.g. spread over job workers)
Mapper = Callable[[list[Task]], list[CutFeatures | None]]


class Simulator:
    """Simulates cuts of a campaign for model states, serially, in a process pool or through a
    given ``mapper``, caching.

    Parameters
    ----------
    cases : list of Case
        The recorded cuts.
    flutes : int
        Flutes of the tool [-].
    spindle_forced : bool
        Whether spindle harmonics count as forced.
    workers : int
        Cuts simulated at once in a pool of this many processes (threads inside a daemonic job
        worker); 1: serially.
    mapper : callable, optional
        ``mapper(tasks) -> features`` simulates the tasks elsewhere (each :class:`Task` carries
        its noise seed, so any mapper gives the features :func:`simulate_task` gives); when
        given, no pool is started.
    """

    def __init__(self, cases: list[Case], flutes: int, spindle_forced: bool, workers: int = 1,
                 mapper: Mapper | None = None):
        self.cases = cases
        self.flutes = flutes
        self.spindle_forced = spindle_forced
        self.workers = max(1, int(workers))
        self.mapper = mapper
        self._pool: Executor | None = None
        self._cache: dict[str, CutFeatures | None] = {}
        self.simulations = 0

    def __enter__(self) -> "Simulator":
        if self.workers > 1 and self.mapper is None:
            if multiprocessing.current_process().daemon:
                # a job worker's process may have no children: threads, since the simulation
                # kernel releases the GIL (``nogil``)
                self._pool = ThreadPoolExecutor(max_workers=self.workers)
            else:
                self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def task(self, state: State, i: int) -> Task:
        c = self.cases[i]
        noise = (0.0, 0.0) if c.features is None else tuple(float(v) if np.isfinite(v) else 0.0
                                                           for v in c.features.noise)
        return Task(state.system_doc(c.variant), c.operation.model_dump(mode="json"), state.sensor, c.rpm,
                    c.depth, c.sample_rate, c.samples, noise, 1000 + c.index, self.flutes, orders(self, c),
                    self.spindle_forced)

    def run(self, state: State, idx) -> dict[int, CutFeatures | None]:
        """Features of the simulated cuts ``idx`` under ``state``."""
        tasks = {i: self.task(state, i) for i in idx}
        keys = {i: repr(t) for i, t in tasks.items()}
        todo = [i for i in tasks if keys[i] not in self._cache]
        if todo:
            if self.mapper is not None:
                results = list(self.mapper([tasks[i] for i in todo]))
                if len(results) != len(todo):
                    raise RuntimeError(f"cut simulations: {len(results)} features for {len(todo)} cuts")
            elif self._pool is not None:
                results = list(self._pool.map(simulate_task, [tasks[i] for i in todo]))
            else:
                results = [simulate_task(tasks[i]) for i in todo]
            self.simulations += len(todo)
            for i, r in zip(todo, results):
                self._cache[keys[i]] = r
        return {i: self._cache[keys[i]] for i in idx}


def orders(sim: Simulator, c: Case) -> int:
    """Spindle orders compared on a cut: up to HARMONIC_MAX_HZ and 30 % of its sample rate."""
    top = min(HARMONIC_MAX_HZ, 0.3 * c.sample_rate)
    return max(2 * sim.flutes, int(top // c.spindle_freq))


# ---------------------------------------------------------------------------------------------
# the per-cut likelihood

@dataclass(frozen=True)
class Scatter:
    """Scatter of the observations between recording and simulation, estimated from the data."""

    force: float  # absolute mean-force scatter of a channel (offset, drift, calibration) [N]
    force_rel: float  # relative mean-force scatter [-]
    #: the absolute scatter of a recording that keeps its amplifier's offset, where others had
    #: theirs removed [N] (None: every recording alike, ``force``)
    force_unzeroed: float | None = None

    def absolute(self, case: Case) -> float:
        """Absolute mean-force scatter of a channel of ``case`` [N]."""
        if self.force_unzeroed is not None and case.zero_offsets is None:
            return self.force_unzeroed
        return self.force

    def mean_force_sigma(self, case: Case, simulated: np.ndarray) -> np.ndarray:
        """Standard deviation of each mean-force channel of ``case`` about its simulation [N]."""
        return np.sqrt(self.absolute(case) ** 2 + (self.force_rel * np.abs(simulated)) ** 2)


def frequency_residual(recorded: float, simulated: float, tooth_freq: float) -> float:
    """Relative residual of a recorded chatter frequency against a simulated one [-]: the distance
    to the nearest member of the simulation's chatter comb f + k f_tooth, |k| <= :data:`COMB_ORDERS`
    or within :data:`COMB_SPAN` of the recorded frequency (regenerative chatter shows as that comb,
    and its largest member is the one read), over the recorded frequency; inf where the
    simulation has no peak."""
    if not (np.isfinite(recorded) and np.isfinite(simulated)):
        return math.inf
    d = recorded - simulated
    if tooth_freq > 0:
        orders = max(COMB_ORDERS, math.floor(COMB_SPAN * recorded / tooth_freq))
        k = max(-orders, min(orders, round(d / tooth_freq)))
    else:
        k = 0
    return abs(d - k * tooth_freq) / recorded


def cut_loglik(case: Case, sim: CutFeatures | None, scatter: Scatter, flutes: int) -> float:
    """Robust log-likelihood of the recording of ``case`` given its simulation ``sim`` [nats]."""
    if sim is None:
        return math.log(LABEL_FLOOR) - 0.5 * CAP**2
    ll = 0.0
    label = case.label
    if label is not None:
        z = math.log(max(sim.ratio, 1e-6) / CHATTER_THRESHOLD) / LABEL_SCALE
        p = 1.0 / (1.0 + math.exp(-max(min(z, 50.0), -50.0)))
        p = min(max(p, LABEL_FLOOR), 1 - LABEL_FLOOR)
        ll += math.log(p if label == "chatter" else 1 - p)
    rec = case.features
    if label == "chatter" and np.isfinite(case.chatter_freq):
        # the recorded chatter frequency names the mode it grows on, whether or not the simulation
        # crosses the threshold: compared with the simulation's largest non-forced peak's comb
        z = frequency_residual(case.chatter_freq, sim.peak_freq, flutes * case.spindle_freq) / FREQ_SIGMA
        ll -= 0.5 * min(z * z, CAP**2)
    if rec is None or rec.chatter or sim.chatter:
        return ll
    sig = scatter.mean_force_sigma(case, sim.mean_force)
    z2 = float(np.mean(((rec.mean_force - sim.mean_force) / sig) ** 2))
    ll -= 0.5 * min(z2, CAP**2)
    ll -= 0.5 * min(harmonic_chi2(case, sim, flutes), CAP**2)
    return ll


def harmonic_chi2(case: Case, sim: CutFeatures, flutes: int) -> float:
    """Mean squared standardised residual of the harmonics of a stable cut (one number per cut)."""
    rec = case.features
    K = min(rec.harmonics.shape[1], sim.harmonics.shape[1])
    n = case.samples
    nb_r = 2.0 * rec.noise[:, None] / math.sqrt(n)
    nb_s = 2.0 * sim.noise[:, None] / math.sqrt(n)
    ar, as_ = rec.harmonics[:, :K], sim.harmonics[:, :K]
    k = np.arange(1, K + 1)
    keep = (k % flutes == 0) | (k < 2 * flutes)
    big = (np.maximum(ar, as_) > 3 * np.maximum(nb_r, nb_s)) & keep[None, :]
    if not big.any():
        return 0.0
    sig = np.sqrt(nb_r**2 + nb_s**2 + (HARMONIC_FLOOR * np.maximum(ar, as_)) ** 2)
    z = (ar - as_) / sig
    return float(np.mean(z[big] ** 2))


def window(sim: CutFeatures | None, w: int) -> CutFeatures | None:
    """The features of simulation ``sim`` recorded after warm-up ``w``: an index of
    :data:`EARLY_WARMUP`, or its length for the last record (after the whole warm-up)."""
    earlier = getattr(sim, "earlier", ())  # None, or a simulation of one record, has no other
    return earlier[w] if 0 <= w < len(earlier) else sim


def window_logliks(cases: list[Case], sims: dict[int, CutFeatures | None], scatter: Scatter, flutes: int,
                   idx) -> np.ndarray:
    """Log-likelihood of the cuts ``idx`` at every warm-up: shape (len(EARLY_WARMUP) + 1, len(idx))."""
    return np.array([[cut_loglik(cases[i], window(sims[i], w), scatter, flutes) for i in idx]
                     for w in range(len(EARLY_WARMUP) + 1)])


def best_window(lls: np.ndarray) -> int:
    """The warm-up of the largest campaign log-likelihood among the rows of ``lls`` (the last,
    the longest, where they tie)."""
    tot = lls.sum(axis=1)
    return int(len(tot) - 1 - np.argmax(tot[::-1]))


def loglik_vector(cases: list[Case], sims: dict[int, CutFeatures | None], scatter: Scatter,
                  flutes: int) -> np.ndarray:
    return np.array([cut_loglik(cases[i], sims[i], scatter, flutes) for i in sorted(sims)])


# ---------------------------------------------------------------------------------------------
# observing and calibrating

def observe_cases(data: CampaignData, notes: list[str]) -> tuple[list[Case], bool]:
    """The cuts of ``data`` with their recorded features; and whether the experimenter's rule
    counts spindle harmonics as forced (the shallow calibration cuts already show them)."""
    c = data.campaign
    flutes = c.model.system.tool.flutes
    raw = []
    for i, cut in enumerate(c.cuts):
        op = c.operation_of(cut)
        if op is None:
            notes.append(f"cut {cut.id}: no complete operation, left out")
            continue
        rec = data.recordings.get(cut.id)
        forces = None
        if rec is not None:
            if "Fx_N" in rec.channels and "Fy_N" in rec.channels:
                forces = np.column_stack([np.asarray(rec.channels["Fx_N"], float),
                                          np.asarray(rec.channels["Fy_N"], float)])
                if forces.shape[0] < 64 or not np.all(np.isfinite(forces)):
                    notes.append(f"cut {cut.id}: signals not used (too short or not finite)")
                    forces = None
            else:
                notes.append(f"cut {cut.id}: signals without Fx_N and Fy_N, not used")
        raw.append((i, cut, op, rec, forces))
    spindle_forced = _spindle_forced(raw, flutes)
    if spindle_forced:
        notes.append("the shallowest cuts show once-per-revolution harmonics: spindle harmonics count as forced "
                     "in the ratio criterion (recordings and simulations alike)")
    cases = []
    for i, cut, op, rec, forces in raw:
        feats, sr, n = None, 50_000.0, 10_000
        if forces is not None:
            sr, n = float(rec.sample_rate), forces.shape[0]
            probe = Case(cut.id, i, float(cut.spindle_speed_rpm), 0.0, op, "", 0.0, sr, n, None, None, float("nan"))
            top = max(2 * flutes, int(min(HARMONIC_MAX_HZ, 0.3 * sr) // probe.spindle_freq))
            feats = cut_features(forces, sr, probe.spindle_freq, flutes, top, spindle_forced)
        cases.append(Case(
            id=cut.id, index=i, rpm=float(cut.spindle_speed_rpm), depth=cut.axial_depth_mm * 1e-3, operation=op,
            variant=cut.workpiece or "(default)", temperature=op.workpiece_temperature_degc, sample_rate=sr,
            samples=n, features=feats, recorded_label=cut.label,
            recorded_freq=float(cut.chatter_frequency_hz) if cut.chatter_frequency_hz else float("nan"),
            zero_offsets=_zero_offsets(rec) if feats is not None else None))
    return cases, spindle_forced


def _zero_offsets(rec: Recording) -> tuple[float, float] | None:
    """The offsets removed from a recording's Fx_N, Fy_N (None where it keeps its own)."""
    z = rec.zero_offsets
    if not z or not all(ch in z for ch in ("Fx_N", "Fy_N")):
        return None
    return float(z["Fx_N"]), float(z["Fy_N"])


def _spindle_forced(raw, flutes: int) -> bool:
    """Whether the shallowest cut of each speed shows once-per-revolution content above the ratio
    threshold (runout: the experimenter then counts only asynchronous content as chatter)."""
    if flutes < 2:
        return False
    shallow: dict[float, tuple] = {}
    for i, cut, op, rec, forces in raw:
        if forces is None:
            continue
        key = cut.spindle_speed_rpm
        if key not in shallow or cut.axial_depth_mm < shallow[key][0]:
            shallow[key] = (cut.axial_depth_mm, forces, float(rec.sample_rate))
    ratios = []
    for rpm, (_, forces, sr) in shallow.items():
        tooth_only = cut_features(forces, sr, rpm / 60.0, flutes, 2 * flutes, False)
        spindle = cut_features(forces, sr, rpm / 60.0, flutes, 2 * flutes, True)
        if not spindle.chatter:
            ratios.append(tooth_only.ratio)
    return bool(ratios) and float(np.median(ratios)) > 0.5 * CHATTER_THRESHOLD


def _design(case: Case, tool: spec.Tool) -> np.ndarray:
    op = case.operation
    geo = spec.operation_to_si(op)
    entry, exit_ = geo.immersion_angles(tool.diameter_mm * 1e-3)
    return mean_force_design(tool.flutes, case.depth, geo.feed_per_tooth, entry, exit_)[:2]


@dataclass(frozen=True)
class ForceFit:
    """Least-squares fit of mean forces against the rigid force law."""

    K: np.ndarray  # Kt, Kr [N/m^2], Kte, Kre [N/m]
    cov: np.ndarray
    rss: float
    residual_scale: float  # robust scale of a channel's residual (of a zeroed recording where some keep their offset) [N]
    cuts: list[int]


#: stable cuts of each kind of recording (zeroed, offset kept) for each to be weighed by its own scatter
MIN_KIND_CUTS = 3


def fit_forces(cases: list[Case], idx: list[int], tool: spec.Tool, edges: bool,
               factors: np.ndarray | None = None) -> ForceFit | None:
    """Fit Kt, Kr (and Kte, Kre with ``edges``) to the mean forces of the stable cuts ``idx``,
    each cut's design scaled by ``factors`` (temperature softening) [-]."""
    rows, ys = [], []
    for j, i in enumerate(idx):
        D = _design(cases[i], tool)
        f = 1.0 if factors is None else float(factors[j])
        rows.append(D[:, [0, 1, 3, 4]] * f)
        ys.append(cases[i].features.mean_force)
    if not rows:
        return None
    X = np.vstack(rows)
    y = np.concatenate(ys)
    cols = [0, 1, 2, 3] if edges else [0, 1]
    if X.shape[0] <= len(cols) + 1:
        return None
    Xc = X[:, cols]
    # recordings whose zero was read off and those that keep their amplifier's offset scatter
    # apart: each kind weighed by its own robust scale, once a first fit gives the residuals
    kept = np.repeat([cases[i].zero_offsets is None for i in idx], 2)
    prior = np.ones(y.size)
    for rnd in range(2):
        w = prior.copy()
        for _ in range(5):  # Huber reweighting: an offset-ridden channel weighs less
            # every coefficient is >= 0 (a negative one is noise, and no cutting law has it)
            sol = optimize.lsq_linear(Xc * w[:, None], y * w, bounds=(0.0, np.inf)).x
            r = y - Xc @ sol
            s = 1.4826 * float(np.median(np.abs(r * prior))) + 1e-9
            w = prior * np.sqrt(np.minimum(1.0, 1.5 * s / np.maximum(np.abs(r * prior), 1e-12)))
        if rnd or min(kept.sum(), (~kept).sum()) < 2 * MIN_KIND_CUTS:
            break
        scale = {k: 1.4826 * float(np.median(np.abs(r[kept == k]))) + 1e-9 for k in (True, False)}
        if scale[True] <= scale[False]:
            break
        prior = np.where(kept, scale[False] / scale[True], 1.0)
    K = np.zeros(4)
    K[cols] = sol
    dof = max(y.size - len(cols), 1)
    s2 = float(np.sum((w * r) ** 2) / dof)
    cov = np.zeros((4, 4))
    cov[np.ix_(cols, cols)] = s2 * np.linalg.pinv((Xc * w[:, None]).T @ (Xc * w[:, None]))
    return ForceFit(K=K, cov=cov, rss=float(np.sum(r**2)), residual_scale=s, cuts=list(idx))


def stable_force_cuts(cases: list[Case], t_ref: float | None = None) -> list[int]:
    return [i for i, c in enumerate(cases)
            if c.features is not None and not c.features.chatter and c.features.ratio < 0.5 * CHATTER_THRESHOLD
            and (t_ref is None or abs(c.temperature - t_ref) < 1e-9)]


def _softening(law: dict, temperature: float) -> float:
    """Force factor (c T)^(-b) of a temperature law at ``temperature`` [degC]."""
    return float((law["scale_c_per_degc"] * temperature) ** (-law["exponent_b"])) if temperature > 0 else 1.0


def _set_cutting(system: dict, K: np.ndarray) -> None:
    cut = system["cutting"]
    cut["kt_n_per_mm2"] = float(max(K[0], 1.0) * 1e-6)
    cut["kr_n_per_mm2"] = float(max(K[1], 0.0) * 1e-6)
    cut["kte_n_per_mm"] = float(max(K[2], 0.0) * 1e-3)
    cut["kre_n_per_mm"] = float(max(K[3], 0.0) * 1e-3)


def calibrate(data: CampaignData, cases: list[Case], t_ref: float,
              notes: list[str]) -> tuple[State, ForceFit | None, list[tuple[float, float]]]:
    """The campaign's own model: modes from its FRFs, Kt and Kr from its stable reference cuts;
    and (frequency [Hz], |angle| [deg]) of each mode the FRFs show turned from the axes."""
    c = data.campaign
    system = c.model.system.model_dump(mode="json")
    tool_frfs = [f for f in c.frfs if f.location == "tool" and f.id in data.frfs]
    if tool_frfs:
        try:
            fit = fit_modes([data.frfs[f.id] for f in tool_frfs])
        except InvalidInputError as exc:
            notes.append(f"calibration: modal fit of the FRFs failed ({exc}); nominal machine modes kept")
            angles = []
        else:
            m = fit.modes
            modes = []
            for j in range(m.count):
                d = np.asarray(m.direction[j], dtype=float)
                axis = next((k for k in range(3) if abs(d[k]) > 1 - 1e-9), None)
                modes.append({"frequency_hz": float(m.omega_n[j] / (2 * np.pi)), "damping_ratio": float(m.zeta[j]),
                              "stiffness_n_per_m": float(m.stiffness[j]),
                              "direction": "xyz"[axis] if axis is not None else [float(v) for v in d]})
            modes, angles = _merge_pairs(modes)
            system["machine"] = {"modes": modes, "frf": None}
            notes.append("calibration: machine modes refitted from the tool-point FRFs "
                         + ", ".join(f"{md['frequency_hz']:.1f} Hz" for md in modes))
            for f, a in angles:
                notes.append(f"calibration: the {f:.1f} Hz mode shows in both direct FRFs, as a mode turned "
                             f"{a:.1f} deg from the axes would (sign not observable from xx and yy); kept "
                             "along its dominant axis, the turn is the cross_coupling hypothesis")
    else:
        notes.append("calibration: no tool-point FRF; the nominal machine modes are the baseline "
                     "(workpiece_mode and cross_coupling are judged against them)")
        angles = []
    ref = stable_force_cuts(cases, t_ref)
    law = system["cutting"].get("temperature_law")
    factors = None if law is None else np.array([_softening(law, cases[i].temperature) for i in ref])
    ff = fit_forces(cases, ref, c.model.system.tool, edges=False, factors=factors)
    if ff is not None:
        _set_cutting(system, ff.K)
        lo = np.sqrt(np.diag(ff.cov)[:2]) * 1.96e-6
        notes.append(f"calibration: Kt {ff.K[0] * 1e-6:.1f} +- {lo[0]:.1f}, Kr {ff.K[1] * 1e-6:.1f} +- {lo[1]:.1f} "
                     f"N/mm2 (95 %) from the mean forces of {len(ref)} stable cuts at {t_ref:g} degC; "
                     "edge terms zero (the edge_forces hypothesis tests them)")
    else:
        notes.append("calibration: too few stable cuts with signals at the reference temperature; "
                     "nominal cutting coefficients kept")
    return State(system), ff, angles


def force_scatter(cases: list[Case], sims: dict, t_ref: float) -> tuple[Scatter, int]:
    """The scatter of mean forces between recordings and simulations ``sims`` (offsets, drift,
    calibration error): a robust scale over the stable reference cuts at ``t_ref``, plus 2 %;
    and the number of cuts it was taken over."""
    ref = [i for i in stable_force_cuts(cases, t_ref) if sims.get(i) is not None and not sims[i].chatter]
    zeroed = [i for i in ref if cases[i].zero_offsets is not None]
    kept = [i for i in ref if cases[i].zero_offsets is None]
    offsets = np.array([o for c in cases if c.zero_offsets is not None for o in c.zero_offsets])
    recorded = [c for c in cases if c.features is not None]
    if not offsets.size or all(c.zero_offsets is not None for c in recorded):
        # one kind of recording only: one scale
        return Scatter(force=_robust_scale(cases, sims, ref), force_rel=0.02), len(ref)
    # some recordings had their zero read off, others keep their amplifier's offset: the latter
    # scatter by that offset too, as large as those removed from the others (where too few of
    # them are stable reference cuts to measure their scatter directly)
    force = _robust_scale(cases, sims, zeroed) if len(zeroed) >= 2 else _robust_scale(cases, sims, ref)
    from_offsets = math.sqrt(force**2 + float(np.mean(offsets**2)))
    unzeroed = _robust_scale(cases, sims, kept) if len(kept) >= 3 else from_offsets
    return Scatter(force=force, force_rel=0.02, force_unzeroed=max(unzeroed, force)), len(ref)


def _robust_scale(cases: list[Case], sims: dict, idx: list[int]) -> float:
    """Robust scale of the mean-force residuals of the cuts ``idx`` (1 N where fewer than two), at least 0.05 N."""
    res = np.array([cases[i].features.mean_force - sims[i].mean_force for i in idx]).ravel()
    scale = 1.4826 * float(np.median(np.abs(res))) if res.size >= 4 else 1.0
    return max(scale, 0.05)


def parabola_vertex(x, y) -> float | None:
    """Abscissa of the maximum of the parabola through three points (x sorted), clipped to
    [x[0], x[2]]; None where the parabola has no maximum."""
    (x0, x1, x2), (y0, y1, y2) = x, y
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    return float(np.clip(-b / (2 * a), x0, x2)) if a < 0 else None


#: steps along the calibration's least-determined direction of (Kt, Kr), in its standard deviations
NUISANCE_STEPS = (-2.0, -1.0, 1.0, 2.0)
#: the parabola's vertex is simulated where it lies at least this far from every step [standard deviations]
VERTEX_GAP = 0.05
#: relative step of Kt and Kr for the gradient of the zero-order limits [-]
GRADIENT_STEP = 0.01
#: depth up to which the zero-order limits are sought for that gradient [m]
GRADIENT_DEPTH = 0.05
#: a calibration that fixes the limits to within this (standard deviation of their log) needs no profile [-]
TIGHT_LIMIT = 0.01


def limit_gradient(cases: list[Case], state: State, idx: list[int]) -> np.ndarray | None:
    """Gradient with respect to (Kt, Kr) [m²/N] of the mean log zero-order limit over the speeds
    and engagements of the cuts ``idx`` under ``state``, by forward differences of
    :data:`GRADIENT_STEP`; None where no cut has a limit up to :data:`GRADIENT_DEPTH` or the
    model is outside the solver's domain.

    The limits are what the labels and chatter of the cuts observe of the coefficients: under a
    Gaussian calibration of covariance S, one such observation moves the coefficients along
    S grad (the gain of a linearised update), the direction :func:`profile_coefficients` steps."""
    from ..stability import compute_lobes

    groups: dict[tuple, tuple] = {}
    for i in idx:
        c = cases[i]
        op = c.operation
        key = (c.variant, op.radial_depth_mm, op.feed_per_tooth_mm, op.milling)
        groups.setdefault(key, (c.variant, op, set()))[2].add(float(c.rpm))
    cut0 = state.system["cutting"]
    K0 = np.array([cut0["kt_n_per_mm2"], cut0["kr_n_per_mm2"]]) * 1e6

    def limits(K):
        out = []
        for variant, op, rpms in groups.values():
            doc = copy.deepcopy(state.system_doc(variant))
            doc["cutting"]["kt_n_per_mm2"], doc["cutting"]["kr_n_per_mm2"] = float(K[0] * 1e-6), float(K[1] * 1e-6)
            si = assemble_system(spec.system_to_si(spec.System.model_validate(doc), op))
            omega = np.array(sorted(rpms)) * 2 * math.pi / 60.0
            out.append(compute_lobes(si, omega, GRADIENT_DEPTH, "zoa").depth_limit)
        return np.concatenate(out) if out else np.array([])

    try:
        b0 = limits(K0)
        steps = [limits(K0 + GRADIENT_STEP * K0[j] * np.eye(2)[j]) for j in range(2)]
    except (InvalidInputError, ValueError) as exc:
        log.warning("zero-order limits for the profile direction failed: %s", exc)
        return None
    ok = np.isfinite(b0) & np.all([np.isfinite(b) for b in steps], axis=0) & (b0 > 0)
    if not ok.any() or not K0[0] > 0 or not K0[1] > 0:
        return None
    g0 = float(np.mean(np.log(b0[ok])))
    return np.array([(float(np.mean(np.log(steps[j][ok]))) - g0) / (GRADIENT_STEP * K0[j]) for j in range(2)])


def profile_coefficients(sim: Simulator, cases: list[Case], base: State, sims0: dict, ff: ForceFit | None,
                         flutes: int, t_ref: float, notes: list[str], what: str = "calibration",
                         among: list[int] | None = None, both: bool = False):
    """The calibrated model with its cutting coefficients moved, within their uncertainty, to the
    value the whole campaign supports best (a profile over the nuisance).

    Mean forces fix one combination of Kt and Kr well and leave the other loose (a campaign's
    offsets and drift are several newtons); the limits and chatter of every cut depend on both.
    The coefficients are stepped along S g, S the calibration's covariance of (Kt, Kr) and g the
    gradient of the cuts' mean log zero-order limit (:func:`limit_gradient`; the least-determined
    eigenvector of S where no cut has a limit), in steps of the standard deviation that S gives
    the limits (or that direction), each step simulated on every cut at the reference temperature ``t_ref`` (the
    calibration's own domain; other temperatures are the softening hypothesis's), and the best
    step under the cut likelihood plus the calibration's Gaussian prior is the baseline. A coefficient error inside the calibration's
    interval then never reads as an effect. Fitted edge terms follow the step by their
    regression on Kt and Kr (the conditional mean of the fit's Gaussian), so the mean forces stay
    explained. Returns the profiled state and its simulations of every cut.

    ``among`` restricts the profile to those cuts (a cross-validation fold's training cuts); the
    simulations returned are then those of ``among`` alone. With ``both`` the best step is then
    stepped the same way along the other direction of (Kt, Kr), the one that leaves the mean limit
    unchanged (orthogonal to the first where S is the unit): where the mean forces also carry edge
    terms, they leave Kt and Kr loose in every direction, and the limits of cuts at different
    engagements and speeds tell Kr from Kt. The campaign's warm-up is profiled with the
    coefficients (:func:`window_logliks`)."""
    if ff is None or not np.all(np.isfinite(ff.cov[:2, :2])):
        return base, sims0
    S = ff.cov[:2, :2]
    cut0 = base.system["cutting"]
    K0 = np.array([cut0["kt_n_per_mm2"] * 1e6, cut0["kr_n_per_mm2"] * 1e6])
    E0 = np.array([cut0["kte_n_per_mm"] * 1e3, cut0["kre_n_per_mm"] * 1e3])
    edges = np.any(np.diag(ff.cov)[2:] > 0)
    gain = ff.cov[2:, :2] @ np.linalg.pinv(S) if edges else np.zeros((2, 2))
    pool = range(len(cases)) if among is None else among
    all_idx = [i for i in pool if abs(cases[i].temperature - t_ref) < 1e-9]
    g = limit_gradient(cases, base, all_idx)
    sd_g = math.sqrt(max(float(g @ S @ g), 0.0)) if g is not None else 0.0
    if sd_g > 0:
        direction, how = S @ g / sd_g, "the direction that moves the cuts' zero-order limits"
        tight = sd_g < TIGHT_LIMIT
    else:
        w, V = np.linalg.eigh(S)
        direction, how = math.sqrt(max(w[-1], 0.0)) * V[:, -1], "their least-determined direction"
        tight = not np.linalg.norm(direction) > 0.01 * K0[0]
    if tight:  # a tight calibration: nothing to profile
        return base, sims0
    scatter, _ = force_scatter(cases, sims0, t_ref)  # the calibrated model's, held fixed over the steps

    def state(dK):
        st = base.copy()
        (Kt, Kr), E = K0 + dK, E0 + gain @ dK
        if Kt <= 0 or Kr < 0:
            return None
        _set_cutting(st.system, np.array([Kt, Kr, max(E[0], 0.0), max(E[1], 0.0)]))
        return st

    def score(sims, t2):  # t2: the squared length of the step in standard deviations
        return float(window_logliks(cases, sims, scatter, flutes, all_idx).sum(axis=1).max()) - 0.5 * t2

    base_score = score(sims0, 0.0)
    best, st, sc = _line_search(sim, all_idx, lambda t: state(t * direction), score, 0.0, base, base_score)
    steps = f"{best:+.2f} standard deviations"
    if both:
        other = _other_direction(S, direction)
        if other is not None:
            start = best * direction
            best2, st, sc = _line_search(sim, all_idx, lambda t: state(start + t * other), score, best**2, st, sc)
            steps += f", then {best2:+.2f} along the other direction"
    sims = sims0 if st is base else sim.run(st, list(pool))
    c = st.system["cutting"]
    notes.append(f"{what}: Kt and Kr profiled along {how} over the cuts at "
                 f"{t_ref:g} degC ({steps}, log-likelihood gain {sc - base_score:.1f}): "
                 f"Kt {c['kt_n_per_mm2']:.1f}, Kr {c['kr_n_per_mm2']:.1f} N/mm2 is the baseline")
    return st, sims


def _other_direction(S: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """The step of one standard deviation of (Kt, Kr) that is orthogonal to ``direction`` (a step
    of one standard deviation) in the metric of the covariance ``S``; None where S is singular."""
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return None
    u = np.linalg.solve(L, direction)
    if not np.linalg.norm(u) > 0:
        return None
    u = u / np.linalg.norm(u)
    return L @ np.array([-u[1], u[0]])


def line_search(score: Callable[[float], float | None], score0: float,
                clip: Callable[[float], float] = lambda t: t) -> tuple[float, float]:
    """The best of the steps ``t`` of :data:`NUISANCE_STEPS` (in standard deviations, each moved
    by ``clip`` into the parameter's domain) and of the vertex of the parabola through the best
    and its neighbours, under ``score(t)`` (None: no model there); t = 0 scores ``score0``.
    Returns (t, its score)."""
    tried = {0.0: score0}

    def add(t):
        if all(abs(t - v) > 1e-3 for v in tried):
            sc = score(t)
            if sc is not None:
                tried[t] = sc

    for t in NUISANCE_STEPS:
        add(clip(t))
    ts = sorted(tried)
    best = max(ts, key=tried.get)
    j = ts.index(best)
    if 0 < j < len(ts) - 1:
        tv = parabola_vertex(ts[j - 1: j + 2], [tried[t] for t in ts[j - 1: j + 2]])
        if tv is not None and all(abs(tv - t) > VERTEX_GAP for t in ts):
            add(tv)
            if tried.get(tv, -math.inf) > tried[best]:
                best = tv
    return best, tried[best]


def _line_search(sim: Simulator, idx: list[int], state: Callable[[float], State | None],
                 score: Callable[[dict, float], float], t0_sq: float, st0: State,
                 score0: float) -> tuple[float, State, float]:
    """:func:`line_search` along a line of states ``state(t)`` simulated on the cuts ``idx``, t = 0
    being ``st0``; ``t0_sq`` is the squared length already stepped, for the prior. Returns (t,
    state, score)."""
    def at(t):
        st = state(t)
        return None if st is None else score(sim.run(st, idx), t0_sq + t * t)

    best, sc = line_search(at, score0)
    return best, (st0 if best == 0.0 else state(best)), sc


#: modes of the two direct FRFs closer than this in frequency are one mode seen in both [-]
PAIR_TOLERANCE = 0.01
#: ... and one of them at least this much stiffer (a turn below 39 deg) [-]
PAIR_RATIO = 1.5


def _merge_pairs(modes: list[dict]) -> tuple[list[dict], list[tuple[float, float]]]:
    """Merge an x and a y mode at one frequency into the dominant one; return the modes and, per
    pair, (frequency [Hz], |angle| [deg]) of the direction that would show in both FRFs that way:
    a mode of stiffness k along (cos a, sin a) gives k / cos^2 a in xx and k / sin^2 a in yy."""
    used, out, angles = set(), [], []
    for i, a in enumerate(modes):
        if i in used:
            continue
        for j in range(i + 1, len(modes)):
            b = modes[j]
            if j in used or {a["direction"], b["direction"]} != {"x", "y"}:
                continue
            dom, weak = (a, b) if a["stiffness_n_per_m"] <= b["stiffness_n_per_m"] else (b, a)
            # two copies of equal strength are as well two orthogonal modes (a symmetric spindle):
            # only an xy FRF could tell, so those stay as they are
            if abs(a["frequency_hz"] - b["frequency_hz"]) <= PAIR_TOLERANCE * a["frequency_hz"] and \
                    weak["stiffness_n_per_m"] > PAIR_RATIO * dom["stiffness_n_per_m"]:
                ang = math.degrees(math.atan(math.sqrt(dom["stiffness_n_per_m"] / weak["stiffness_n_per_m"])))
                used |= {i, j}
                out.append(dom)
                angles.append((dom["frequency_hz"], ang))
                break
        else:
            out.append(a)
            used.add(i)
    return out, angles
