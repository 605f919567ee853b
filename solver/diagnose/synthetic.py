"""Synthetic campaigns with a concealed effect, to prove that a diagnosis finds it.

Two kinds:

- Shop-floor-like campaigns recorded from the time-domain simulator (:func:`draw_campaign`,
  :func:`simulate_shop_campaign`, :func:`generate_campaign`, :func:`write_generated`): a 2-4
  flute end mill in aluminium at 25-50 % radial immersion, a block and a tall bar on the
  dynamometer, 49 cuts at 25, 50 and 100 degC in a low and a high speed band, each simulated
  with :func:`~solver.simulate.simulate_cut` from a truth model (the nominal model's machine and
  coefficients without their calibration errors, plus one effect of :data:`EFFECTS` or none) and
  recorded through a dynamometer chain; labels by the spectrum-ratio criterion on the stored
  forces; tool-point FRFs; a truth file (``<id>.truth.json``) beside each campaign.
- Fast label campaigns on a :class:`~.likelihood.ModelState` (:func:`make_campaign`): each cut's
  label is drawn from the truth's zero-order limit with a logistic margin; a chatter cut records
  the truth's chatter frequency with a relative scatter; stable cuts may carry force recordings of
  the truth's rigid force law, framed by idle time with amplifier offset, drift and noise.
  :func:`simulated_campaign` records a list of planned cuts with the simulator instead.
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass

import numpy as np

from .. import spec
from ..dynamics.build import assemble_system
from ..errors import InvalidInputError
from ..io.campaign import CampaignData
from ..io.models import Campaign, CutEntry, NominalModel, SignalsEntry
from ..io.signals import Recording
from ..identify.chatter import CHATTER_THRESHOLD
from ..identify.coefficients import rigid_cut_forces
from .likelihood import ModelState, Predictor
from .observations import CutObservation, cut_geometry

log = logging.getLogger(__name__)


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
        si = assemble_system(spec.system_to_si(spec.System.model_validate(truth.system_doc(pc.workpiece)),
                                               op))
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


# ---------------------------------------------------------------------------------------------
# Concealed-effect campaigns recorded from the time-domain simulator
# ---------------------------------------------------------------------------------------------

#: the concealed effects a generated campaign may hide (``"none"``: the nominal model is right
#: up to calibration error)
EFFECTS = ("none", "workpiece_mode", "temperature_softening", "process_damping", "runout",
           "sensor_dynamics", "edge_forces", "cross_coupling")
#: format tag of the truth file written beside a generated campaign
TRUTH_FORMAT = "concealed-effect-truth/1"
GENERATOR = "millstab.solver.diagnose.synthetic/1"
#: the two fixtures on the dynamometer
BLOCK, BAR = "block", "bar"
#: ratio-criterion threshold of the labels: the project's one threshold
LABEL_THRESHOLD = CHATTER_THRESHOLD
#: dynamometer ranges a shop chooses from [N]
RANGES_N = (250.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0)
LOW_BAND_RPM = (600.0, 2500.0)
#: least warm-up before a record, in tooth periods (regenerative transients die out) [-]
WARMUP_TEETH = 20
#: warm-up the dynamometer's resonance sees before the record (its transient dies out) [s]
SENSOR_LEAD_S = 0.02
HIGH_BAND_RPM = (9000.0, 24000.0)


@dataclass(frozen=True)
class ShopCut:
    """One cut of a generated campaign's plan.

    Parameters
    ----------
    id : str
    spindle_speed_rpm, axial_depth_mm, feed_per_tooth_mm : float
    workpiece : str
        ``"block"`` or ``"bar"``.
    temperature_degc : float
        Workpiece preheat temperature [degC].
    role : str
        Why the cut is in the plan: ``"feed"`` (shallow cut at another feed, for the cutting
        coefficients), ``"ladder"`` (depth ladder on the block at 25 degC), ``"fixture"`` (depth
        ladder on the bar), ``"temperature"`` (a cut at 50 or 100 degC).
    """

    id: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    feed_per_tooth_mm: float
    workpiece: str
    temperature_degc: float
    role: str


@dataclass(frozen=True)
class ShopCampaign:
    """A drawn campaign before its cuts are simulated: truth, nominal model, plan, chain.

    Parameters
    ----------
    campaign_id : str
        Opaque name (it does not reveal the effect).
    seed : int
        Seed the campaign was drawn from.
    effect : str
        One of :data:`EFFECTS`.
    parameters : dict
        The effect's parameters under the names of the truth files and of the diagnosis report.
    truth_systems : dict of str to dict
        Truth ``system`` document (``system.md``) of each fixture.
    nominal_system, operation : dict
        The campaign's nominal model (what the shop believes) and default operation.
    sensor : dict or None
        Dynamometer resonance (``frequency_hz``, ``damping_ratio``) of a ``sensor_dynamics``
        campaign; None for a dynamometer flat over the band.
    cuts : tuple of ShopCut
    plan : dict
        Speeds and depths the plan was made from (nominal limits at the high speeds).
    measurement : dict
        Record length, warm-up, sample rate, noise levels of the chain and of the FRFs.
    title : str
    """

    campaign_id: str
    seed: int
    effect: str
    parameters: dict
    truth_systems: dict
    nominal_system: dict
    operation: dict
    sensor: dict | None
    cuts: tuple
    plan: dict
    measurement: dict
    title: str


@dataclass(frozen=True)
class GeneratedCampaign:
    """A generated campaign, its truth document and what it cost.

    Parameters
    ----------
    data : CampaignData
        The campaign (write it with :func:`~solver.io.write_campaign`).
    truth : dict
        The truth file's document (format :data:`TRUTH_FORMAT`).
    elapsed : float
        Wall time of the generation [s].
    """

    data: CampaignData
    truth: dict
    elapsed: float


def _round_to(x: float, step: float) -> float:
    return float(round(step * round(x / step), 9))


def _mode(f: float, zeta: float, k: float, direction) -> dict:
    return {"frequency_hz": round(float(f), 2), "damping_ratio": round(float(zeta), 5),
            "stiffness_n_per_m": float(f"{k:.4g}"), "direction": direction}


def _zoa_limits(system_doc: dict, operation: dict, rpm: np.ndarray, max_depth_mm: float = 10.0) -> np.ndarray:
    """Zero-order limit of a system at speeds ``rpm`` [mm] (NaN: stable up to ``max_depth_mm``)."""
    from ..stability import compute_lobes

    si = assemble_system(spec.system_to_si(spec.System.model_validate(system_doc),
                                         spec.Operation.model_validate(operation)))
    lobes = compute_lobes(si, np.asarray(rpm, dtype=float) * 2 * np.pi / 60, max_depth_mm * 1e-3, method="zoa")
    return np.asarray(lobes.depth_limit, dtype=float) * 1e3


def campaign_id_for(seed: int, index: int = 0) -> str:
    """The opaque id of the ``index``-th campaign drawn from ``seed``."""
    import hashlib

    return "campaign_" + hashlib.sha1(f"millstab-concealed-{seed}-{index}".encode()).hexdigest()[:10]


def draw_campaign(effect: str, seed: int, index: int = 0) -> ShopCampaign:
    """Draw a shop-floor-like campaign concealing ``effect``.

    The base campaign (tool, immersion, milling direction, machine modes, cutting coefficients,
    calibration errors of the nominal model, plan, chain levels) depends on ``seed`` only; the
    effect's parameters come from a second stream. Two effects drawn with the same seed therefore
    differ by the effect alone, which is what the tests compare.

    Parameters
    ----------
    effect : str
        One of :data:`EFFECTS`.
    seed : int
    index : int
        Position in a benchmark set (part of the campaign id).

    Returns
    -------
    ShopCampaign
    """
    if effect not in EFFECTS:
        raise InvalidInputError("effect", effect, "one of " + ", ".join(EFFECTS))
    rng = np.random.default_rng([seed, 0])
    erng = np.random.default_rng([seed, 1 + EFFECTS.index(effect)])

    # ---- tool, operation, aluminium
    flutes = int(rng.choice([2, 3, 4]))
    diameter = float(rng.choice([8.0, 10.0, 12.0, 16.0]))
    helix = float(rng.choice([15.0, 20.0, 30.0]))
    immersion = float(rng.uniform(0.25, 0.5))
    radial = _round_to(immersion * diameter, 0.1)
    milling = str(rng.choice(["down", "up"]))
    feed = float(rng.choice([0.05, 0.08, 0.1]))
    kt = _round_to(rng.uniform(700.0, 1000.0), 1.0)
    kr = _round_to(kt * rng.uniform(0.25, 0.4), 1.0)
    operation = {"radial_depth_mm": radial, "feed_per_tooth_mm": feed, "milling": milling,
                 "workpiece_temperature_degc": 25.0}

    # ---- machine: an x and a y mode close together, a stiffer third one; scaled so that the
    # absolute (zero-order) limit lies in 0.9-1.4 mm, where the depth ladders cross it
    fx, fy = rng.uniform(1200.0, 3000.0), rng.uniform(1200.0, 3000.0)
    f3 = max(fx, fy) * rng.uniform(1.4, 1.9)
    kx, ky = rng.uniform(0.8, 1.6), rng.uniform(0.8, 1.6)
    modes = [[fx, rng.uniform(0.015, 0.04), kx, "x"], [fy, rng.uniform(0.015, 0.04), ky, "y"],
             [f3, rng.uniform(0.02, 0.04), 3.0 * max(kx, ky), str(rng.choice(["x", "y"]))]]

    def system_doc(mode_list, cutting_extra=None, tool_extra=None, workpiece=None) -> dict:
        return {
            "tool": {"diameter_mm": diameter, "flutes": flutes, "helix_angle_deg": helix, **(tool_extra or {})},
            "cutting": {"kt_n_per_mm2": kt, "kr_n_per_mm2": kr, **(cutting_extra or {})},
            "machine": {"modes": [_mode(*m) for m in mode_list]},
            **({"workpiece": {"modes": workpiece}} if workpiece else {}),
        }

    speeds_all = np.linspace(LOW_BAND_RPM[0], HIGH_BAND_RPM[1], 160)
    unit = [[f, z, 1e7 * k, d] for f, z, k, d in modes]
    b_unit = np.nanmin(_zoa_limits(system_doc(unit), operation, speeds_all, max_depth_mm=1e4))
    scale = rng.uniform(0.9, 1.4) / b_unit
    truth_modes = [[f, z, 1e7 * k * scale, d] for f, z, k, d in modes]
    base = system_doc(truth_modes)

    # ---- nominal model: modes and coefficients off by calibration errors
    nominal_modes = [[f * (1 + np.clip(rng.normal(0, 0.012), -0.03, 0.03)),
                      z * (1 + rng.uniform(-0.15, 0.15)),
                      k * (1 + rng.uniform(-0.12, 0.12)), d] for f, z, k, d in truth_modes]
    nominal = system_doc(nominal_modes)
    nominal["cutting"] = {"kt_n_per_mm2": _round_to(kt * (1 + rng.uniform(-0.15, 0.15)), 1.0),
                          "kr_n_per_mm2": _round_to(kr * (1 + rng.uniform(-0.2, 0.2)), 1.0)}

    # ---- plan (from the nominal model, as the shop plans it)
    low1 = _round_to(rng.uniform(600.0, 1300.0), 10.0)
    low2 = _round_to(rng.uniform(1400.0, 2500.0), 10.0)
    high = np.arange(HIGH_BAND_RPM[0], HIGH_BAND_RPM[1] + 1, 60.0)
    lim = _zoa_limits(nominal, operation, high)
    lim_f = np.where(np.isfinite(lim), lim, 10.0)
    h_peak = float(high[int(np.argmax(lim_f))])
    h_valley = float(high[int(np.argmin(lim_f))])
    h_mid = float(high[int(np.argmin(np.abs(lim_f - 1.6 * lim_f.min())))])
    blim = {"H_peak": float(lim_f.max()), "H_valley": float(lim_f.min()),
            "H_mid": float(lim_f[high == h_mid][0])}
    t_start = max(0.5, np.floor(2 * blim["H_mid"]) / 2 - 0.5)
    temp_ladder = [float(t_start + 0.5 * i) for i in range(4)]
    feeds = [_round_to(feed * m, 0.005) for m in (0.5, 1.0, 1.5)]
    ladder = [0.5, 1.0, 1.5, 2.0, 2.5]
    plan_cuts: list[tuple] = []
    for s in (low2, h_peak):
        plan_cuts += [(s, 0.5, f, BLOCK, 25.0, "feed") for f in feeds]
    for s in (low1, low2, h_valley, h_mid, h_peak):
        plan_cuts += [(s, a, feed, BLOCK, 25.0, "ladder") for a in ladder]
    for s in (low1, h_mid):
        plan_cuts += [(s, a, feed, BAR, 25.0, "fixture") for a in ladder[:4]]
    for temp in (50.0, 100.0):
        plan_cuts += [(h_peak, 0.5, feed, BLOCK, temp, "temperature")]
        plan_cuts += [(h_mid, a, feed, BLOCK, temp, "temperature") for a in temp_ladder]
    cuts = tuple(ShopCut(f"c{i + 1:03d}", float(s), float(a), float(f), w, float(t), role)
                 for i, (s, a, f, w, t, role) in enumerate(plan_cuts))

    measurement = {
        "sample_rate_hz": 50_000.0, "record_s": 0.2, "warmup_s": float(_round_to(rng.uniform(0.1, 0.15), 0.01)),
        "lowpass_hz": 20_000.0, "noise_rel_of_range": float(rng.uniform(0.01, 0.02)),
        "offset_rel_of_full_scale": 0.002, "drift_rel_of_full_scale": 0.002, "bits": 16,
        "frf_noise_rel": float(rng.uniform(0.01, 0.03)), "sims_threshold": LABEL_THRESHOLD,
    }

    # ---- the effect, in the truth only
    truth = {BLOCK: copy.deepcopy(base), BAR: copy.deepcopy(base)}
    parameters: dict = {}
    sensor = None
    dom = min(truth_modes, key=lambda m: m[2] * m[1])  # the dynamically most flexible mode
    if effect == "workpiece_mode":
        f_w = _round_to(erng.uniform(500.0, 1500.0), 0.1)
        z_w = float(erng.uniform(0.01, 0.03))
        # a tall thin bar: more flexible than the machine (dynamic stiffness k zeta 0.3-0.8 of its
        # most flexible mode 0.2-0.5), mostly bending across the feed
        k_w = float(f"{erng.uniform(0.2, 0.5) * dom[2] * dom[1] / z_w:.3g}")
        direction = str(erng.choice(["x", "y", "y", "y"]))
        truth[BAR]["workpiece"] = {"modes": [_mode(f_w, z_w, k_w, direction)]}
        parameters = {"frequency_hz": f_w, "stiffness_n_per_m": k_w, "damping_ratio": round(z_w, 5),
                      "direction": direction, "workpiece": BAR}
    elif effect == "temperature_softening":
        b = round(float(erng.uniform(0.12, 0.3)), 4)
        for doc in truth.values():
            doc["cutting"]["temperature_law"] = {"scale_c_per_degc": 0.04, "exponent_b": b}
        parameters = {"scale_c_per_degc": 0.04, "exponent_b": b}
    elif effect == "process_damping":
        # as much added damping at the slow ladder's limit as the flexible mode has, within a factor
        v_low = 0.5 * diameter * 1e-3 * low1 * 2 * np.pi / 60
        c_modal = 2 * dom[1] * dom[2] / (2 * np.pi * dom[0])
        c = float(f"{erng.uniform(0.6, 1.5) * c_modal * v_low / 1.2e-3:.3g}")
        for doc in truth.values():
            doc["cutting"]["process_damping"] = {"coefficient_n_per_m": c}
        parameters = {"coefficient_n_per_m": c}
    elif effect == "runout":
        r = round(float(erng.uniform(0.1, 0.25) * feed * 1e3), 2)
        ang = round(float(erng.uniform(0.0, 360.0)), 1)
        for doc in truth.values():
            doc["tool"].update({"runout_um": r, "runout_angle_deg": ang})
        parameters = {"runout_um": r, "runout_angle_deg": ang}
    elif effect == "sensor_dynamics":
        sensor = {"frequency_hz": _round_to(erng.uniform(1500.0, 4000.0), 1.0),
                  "damping_ratio": round(float(erng.uniform(0.02, 0.06)), 4)}
        parameters = dict(sensor)
    elif effect == "edge_forces":
        kte, kre = round(float(erng.uniform(15.0, 40.0)), 2), round(float(erng.uniform(10.0, 30.0)), 2)
        for doc in truth.values():
            doc["cutting"].update({"kte_n_per_mm": kte, "kre_n_per_mm": kre})
        parameters = {"kte_n_per_mm": kte, "kre_n_per_mm": kre}
    elif effect == "cross_coupling":
        theta = round(float(erng.uniform(15.0, 40.0) * erng.choice([-1.0, 1.0])), 2)
        c, s = np.cos(np.radians(theta)), np.sin(np.radians(theta))
        rot = {"x": [round(c, 6), round(s, 6), 0.0], "y": [round(-s, 6), round(c, 6), 0.0]}
        for doc in truth.values():
            for m in doc["machine"]["modes"]:
                m["direction"] = rot[m["direction"]]
        parameters = {"rotation_deg": theta}

    title = (f"Stability test, D{diameter:g} {flutes}-flute end mill, helix {helix:g} deg, Al 7075, "
             f"{100 * radial / diameter:.0f}% radial immersion, {milling} milling")
    plan = {"L1": low1, "L2": low2, "H_peak": h_peak, "H_valley": h_valley, "H_mid": h_mid,
            "nominal_blim_mm": blim, "nominal_bcrit_mm": float(np.nanmin(_zoa_limits(nominal, operation, speeds_all))),
            "depth_ladder_mm": ladder, "temp_ladder": temp_ladder, "feeds_mm": feeds}
    return ShopCampaign(campaign_id=campaign_id_for(seed, index), seed=int(seed), effect=effect,
                        parameters=parameters, truth_systems=truth, nominal_system=nominal, operation=operation,
                        sensor=sensor, cuts=cuts, plan=plan, measurement=measurement, title=title)


def _simulate_shop_cut(job: tuple) -> dict:
    """Simulate one cut of a campaign (module level: runs in a process pool)."""
    from ..simulate import simulate_cut

    system_doc, operation, rpm, depth_mm, fs, record_s, warmup_s = job
    flutes = system_doc["tool"]["flutes"]
    # the cut runs for the warm-up, and at least WARMUP_TEETH tooth periods, before the record
    warmup_s = max(warmup_s, WARMUP_TEETH * 60.0 / (rpm * flutes))
    si = assemble_system(spec.system_to_si(spec.System.model_validate(system_doc),
                                         spec.Operation.model_validate(operation)))
    revs = int(np.ceil((record_s + warmup_s) * rpm / 60.0)) + 1
    res = simulate_cut(si, rpm * 2 * np.pi / 60, depth_mm * 1e-3, revolutions=revs, sample_rate=fs,
                       surface="angular", ramp_revolutions=0.3 * warmup_s * rpm / 60.0)
    # the record and, before it, the part of the warm-up the dynamometer's own transient needs
    n = int(round((record_s + SENSOR_LEAD_S) * fs))
    return {"force": np.ascontiguousarray(res.force_true[-n:, :2]), "stable": bool(res.stable),
            "growth": float(res.growth), "multiplier": float(res.multiplier), "sims_ratio": float(res.sims_ratio),
            "chatter_freq": float(res.chatter_freq), "period": float(res.period), "elapsed": float(res.elapsed)}


def ratio_label(forces: np.ndarray, sample_rate: float, spindle_speed_rpm: float, flutes: int,
                sync_reference: float | None = None) -> dict:
    """The spectrum-ratio criterion on a record, as the truth file holds it.

    A thin wrapper of :func:`~solver.identify.chatter.spectrum_ratio` (whole revolutions at the
    end of the record, force-vector amplitudes).

    Parameters
    ----------
    forces : ndarray, shape (n, 2)
        Recorded Fx, Fy [N].
    sample_rate : float
        [Hz].
    spindle_speed_rpm : float
    flutes : int
    sync_reference : float, optional
        Once-per-revolution ratio of the campaign's shallow calibration cuts
        (:func:`~solver.identify.chatter.sync_reference`); None: every non-tooth bin counts.

    Returns
    -------
    dict
        ``ratio``, ``frequency_hz`` (of the counted peak; None when none), ``ratio_async``,
        ``ratio_sync``, ``revolutions``, ``tooth_amplitude_N``, ``rule``.
    """
    from ..identify.chatter import spectrum_ratio

    x = np.asarray(forces, dtype=float)
    f = spectrum_ratio({"Fx_N": x[:, 0], "Fy_N": x[:, 1]}, sample_rate, spindle_speed_rpm / 60.0, flutes,
                       sync_reference=sync_reference, threshold=LABEL_THRESHOLD)
    return {"ratio": f.ratio, "frequency_hz": f.chatter_freq if np.isfinite(f.chatter_freq) else None,
            "ratio_async": f.ratio_async, "ratio_sync": f.ratio_sync, "revolutions": f.revolutions,
            "tooth_amplitude_N": f.tooth_amplitude, "rule": f.rule}


def simulate_shop_campaign(drawn: ShopCampaign, workers: int = 1, cut_ids=None) -> GeneratedCampaign:
    """Record every cut of a drawn campaign with the time-domain simulator and the dynamometer chain.

    Each cut is simulated with :func:`~solver.simulate.simulate_cut` from the truth model of its
    fixture, for the warm-up and the record. The force on the workpiece goes through the
    dynamometer's resonance (``sensor_dynamics`` only, :func:`~solver.simulate.apply_sensor`,
    from :data:`SENSOR_LEAD_S` before the record), and its last ``record_s`` through the
    acquisition chain
    (:func:`~solver.simulate.record_chain`: zero-phase anti-alias low-pass, noise, offset,
    drift, 16-bit quantisation over a range chosen for the campaign's largest force). Labels and
    chatter frequencies are the ratio criterion on the stored forces (:func:`ratio_label`);
    where the shallow feed cuts already show once-per-revolution content, only asynchronous
    content counts, plus synchronous content well above theirs. FRFs xx and yy at the tool point
    are synthesised from the truth machine modes with complex noise.

    Parameters
    ----------
    drawn : ShopCampaign
    workers : int
        Processes simulating cuts in parallel (1: in this process).
    cut_ids : iterable of str, optional
        Record only these cuts (fast tests); default all.

    Returns
    -------
    GeneratedCampaign
    """
    from concurrent.futures import ProcessPoolExecutor

    from ..dynamics.modal_fit import synthesize_frf
    from ..io.models import FrfEntry
    from ..model import Frf
    from ..simulate import DynamometerChain, SensorModel, apply_sensor, record_chain

    t0 = time.perf_counter()
    meas = drawn.measurement
    fs, record_s, warmup_s = meas["sample_rate_hz"], meas["record_s"], meas["warmup_s"]
    cuts = [c for c in drawn.cuts if cut_ids is None or c.id in set(cut_ids)]
    if not cuts:
        raise InvalidInputError("cut_ids", cut_ids, "ids of cuts of the plan")
    flutes = drawn.nominal_system["tool"]["flutes"]

    def op_of(c: ShopCut) -> dict:
        return {**drawn.operation, "feed_per_tooth_mm": c.feed_per_tooth_mm,
                "workpiece_temperature_degc": c.temperature_degc}

    jobs = [(drawn.truth_systems[c.workpiece], op_of(c), c.spindle_speed_rpm, c.axial_depth_mm, fs, record_s,
             warmup_s) for c in cuts]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            sims = list(pool.map(_simulate_shop_cut, jobs))
    else:
        sims = [_simulate_shop_cut(j) for j in jobs]

    # a cut whose response diverged (a displacement of a tool radius: the tool would have broken)
    # has no record to keep: a shop stops such a cut, and it leaves the campaign
    n_rec = int(round(record_s * fs))
    dropped = [{"id": c.id, "reason": "the simulated response diverged before the record"}
               for c, s in zip(cuts, sims) if len(s["force"]) < n_rec]
    if dropped:
        keep = [len(s["force"]) >= n_rec for s in sims]
        cuts = [c for c, k in zip(cuts, keep) if k]
        sims = [s for s, k in zip(sims, keep) if k]
        log.info("cuts dropped from the campaign", extra={"campaign_id": drawn.campaign_id, "cuts": dropped})
        if not cuts:
            raise InvalidInputError("cut_ids", cut_ids, "cuts whose simulated response stays bounded")

    # ---- measurement chain
    sensor = None if drawn.sensor is None else SensorModel(resonance=drawn.sensor["frequency_hz"],
                                                           damping_ratio=drawn.sensor["damping_ratio"])
    measured = [(s["force"] if sensor is None else apply_sensor(s["force"], fs, sensor))[-n_rec:] for s in sims]
    for s in sims:
        s["force"] = s["force"][-n_rec:]
    peak = max(float(np.abs(m).max()) for m in measured)
    full_scale = next((r for r in RANGES_N if r >= 1.25 * peak), RANGES_N[-1])
    rng = np.random.default_rng([drawn.seed, 99])
    stored = []
    for c, m in zip(cuts, measured):
        chain = DynamometerChain(full_scale=full_scale, lowpass=meas["lowpass_hz"],
                                 noise=meas["noise_rel_of_range"], offset=meas["offset_rel_of_full_scale"],
                                 drift=meas["drift_rel_of_full_scale"], bits=meas["bits"],
                                 seed=int(rng.integers(2**31)) + int(c.id[1:]))
        stored.append(record_chain(m, fs, chain))

    # ---- labels: the ratio criterion; asynchronous content only if the feed cuts show runout
    from ..identify.chatter import spectrum_ratio
    from ..identify.chatter import sync_reference as once_per_rev_reference

    calib = [spectrum_ratio({"Fx_N": x[:, 0], "Fy_N": x[:, 1]}, fs, c.spindle_speed_rpm / 60.0, flutes)
             for c, x in zip(cuts, stored) if c.role == "feed"]
    sync_ref = once_per_rev_reference(calib) if calib else None
    labels = [ratio_label(x, fs, c.spindle_speed_rpm, flutes, sync_ref) for c, x in zip(cuts, stored)]

    # ---- FRFs at the tool point, from the truth machine
    machine = spec.system_to_si(spec.System.model_validate(drawn.truth_systems[BLOCK]),
                                spec.Operation.model_validate(drawn.operation)).machine
    f_top = float(np.ceil(1.5 * machine.omega_n.max() / (2 * np.pi) / 500.0) * 500.0)
    freq = np.arange(0.0, f_top + 0.5, 2.0)
    frf_entries, frfs = [], {}
    frng = np.random.default_rng([drawn.seed, 98])
    for axis in ("x", "y"):
        g = synthesize_frf(machine, freq, axis, axis)
        sigma = meas["frf_noise_rel"] * float(np.abs(g).max()) / np.sqrt(2)
        g = g + sigma * (frng.standard_normal(freq.size) + 1j * frng.standard_normal(freq.size))
        fid = f"tcp_{axis}{axis}"
        frf_entries.append(FrfEntry(id=fid, excitation=axis, response=axis, file=f"frf/{fid}.csv"))
        frfs[fid] = Frf(excitation=axis, response=axis, freq=freq, receptance=g)

    # ---- campaign
    entries, recordings = [], {}
    for c, x, lab in zip(cuts, stored, labels):
        chatter = lab["ratio"] > LABEL_THRESHOLD
        entries.append(CutEntry(
            id=c.id, spindle_speed_rpm=c.spindle_speed_rpm, axial_depth_mm=c.axial_depth_mm,
            radial_depth_mm=drawn.operation["radial_depth_mm"], feed_per_tooth_mm=c.feed_per_tooth_mm,
            milling=drawn.operation["milling"], workpiece=c.workpiece, workpiece_temperature_degc=c.temperature_degc,
            signals=SignalsEntry(file=f"cuts/{c.id}.csv", sample_rate_hz=fs),
            label="chatter" if chatter else "stable",
            chatter_frequency_hz=round(lab["frequency_hz"], 1) if chatter and lab["frequency_hz"] else None,
        ))
        recordings[c.id] = Recording(sample_rate=fs, channels={"Fx_N": x[:, 0], "Fy_N": x[:, 1]})
    workpieces = {
        BLOCK: {"description": "150 x 100 x 50 mm aluminium block bolted on the dynamometer"},
        BAR: {"description": "vertical aluminium bar clamped on the dynamometer, 120 mm high, 12 mm wide "
                             "(cut near the top)", "bar_height_mm": 120, "bar_width_mm": 12},
    }
    camp = Campaign(title=drawn.title, model=nominal_model(drawn.nominal_system, drawn.operation),
                    workpieces=workpieces, frfs=frf_entries, cuts=entries)
    data = CampaignData(campaign=camp, frfs=frfs, recordings=recordings)

    # ---- truth document
    nominal_limit = dict(zip(
        sorted({c.spindle_speed_rpm for c in cuts}),
        _zoa_limits(drawn.nominal_system, drawn.operation, np.array(sorted({c.spindle_speed_rpm for c in cuts})))))
    truth_cuts = []
    for c, s, x, lab in zip(cuts, sims, stored, labels):
        clean = ratio_label(s["force"], fs, c.spindle_speed_rpm, flutes, sync_ref)
        lim = nominal_limit[c.spindle_speed_rpm]
        truth_cuts.append({
            "id": c.id, "role": c.role, "truth_stable": s["stable"],
            "stability": {"stable": s["stable"], "growth_per_period": s["multiplier"], "growth": s["growth"],
                          "sims_ratio_clean": s["sims_ratio"], "period_s": s["period"],
                          "chatter_frequency_hz": None if not np.isfinite(s["chatter_freq"]) else s["chatter_freq"]},
            "label": "chatter" if lab["ratio"] > LABEL_THRESHOLD else "stable", "label_basis": lab["rule"],
            "sims_measured": lab, "sims_clean": clean,
            "mean_force_N": [float(v) for v in s["force"].mean(axis=0)],
            "max_abs_force_N": float(np.abs(s["force"]).max()),
            "nominal": {"zoa_limit_mm": None if not np.isfinite(lim) else float(lim),
                        "zoa_stable": bool(not np.isfinite(lim) or c.axial_depth_mm < lim)},
            "elapsed_s": s["elapsed"],
        })
    truth = {
        "format": TRUTH_FORMAT, "generator": GENERATOR, "seed": drawn.seed, "campaign_id": drawn.campaign_id,
        "effect": drawn.effect, "parameters": drawn.parameters, "effect_details": {},
        "truth_model": {"systems": drawn.truth_systems, "operation": drawn.operation,
                        "sensor_dynamics": drawn.sensor,
                        "measured_force": "cutting force on the workpiece (dynamometer frame)"},
        "nominal_model": {"system": drawn.nominal_system, "operation": drawn.operation},
        "plan": drawn.plan,
        "dropped_cuts": dropped,
        "measurement": {**meas, "dynamometer_range_N": full_scale, "quantisation_lsb_N": 2 * full_scale / 2**16,
                        "label_rule": "non-tooth" if sync_ref is None else "asynchronous",
                        "sync_reference": sync_ref},
        "visibility": {
            "labels_differing_from_nominal_prediction": sum(
                (t["label"] == "stable") != t["nominal"]["zoa_stable"] for t in truth_cuts),
            "truth_stability_differing_from_nominal": sum(
                t["truth_stable"] != t["nominal"]["zoa_stable"] for t in truth_cuts),
            "labels_differing_from_truth": sum((t["label"] == "stable") != t["truth_stable"] for t in truth_cuts),
            "cuts": len(truth_cuts)},
        "cuts": truth_cuts,
        "elapsed_s": time.perf_counter() - t0,
    }
    log.info("generated campaign", extra={"campaign_id": drawn.campaign_id, "effect": drawn.effect,
                                          "cuts": len(cuts), "elapsed_s": round(truth["elapsed_s"], 2)})
    return GeneratedCampaign(data=data, truth=truth, elapsed=truth["elapsed_s"])


def generate_campaign(effect: str, seed: int, index: int = 0, workers: int = 1, cut_ids=None) -> GeneratedCampaign:
    """Draw (:func:`draw_campaign`) and record (:func:`simulate_shop_campaign`) a campaign."""
    return simulate_shop_campaign(draw_campaign(effect, seed, index), workers=workers, cut_ids=cut_ids)


def benchmark_set(n: int = len(EFFECTS), seed: int = 0) -> list[tuple[str, int, int]]:
    """(effect, seed, index) of the ``n`` campaigns of a benchmark: the effects in turn, one seed each."""
    if n < 1:
        raise InvalidInputError("n", n, ">= 1")
    return [(EFFECTS[i % len(EFFECTS)], int(seed) * 1000 + i, i) for i in range(n)]


def write_generated(gen: GeneratedCampaign, folder, as_zip: bool = False):
    """Write a generated campaign as ``folder/<id>`` (or ``<id>.zip``) and its truth beside it.

    Returns
    -------
    (Path, Path)
        The campaign and the ``<id>.truth.json`` file.
    """
    import json
    from pathlib import Path

    from ..io.campaign import write_campaign

    folder = Path(folder)
    cid = gen.truth["campaign_id"]
    target = write_campaign(gen.data, folder / (cid + (".zip" if as_zip else "")))
    truth_path = folder / f"{cid}.truth.json"
    truth_path.write_text(json.dumps(gen.truth, indent=1) + "\n")
    return target, truth_path
