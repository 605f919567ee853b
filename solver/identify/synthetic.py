"""Synthetic campaigns made from a known truth, to prove that identification gives it back.

FRFs come from known modes plus complex Gaussian noise; force recordings from the rigid-cut force
model of :mod:`.coefficients` with known coefficients (and temperature law), framed by idle time
before and after the cut, with entry/exit ramps, amplifier offset and linear drift, and noise. A
cut may carry a chatter component (a growing sinusoid at a free frequency) to exercise the
classifier without a time-domain simulation; :func:`recording_from_simulation` frames a simulated
cut (:func:`solver.simulate.simulate_cut`) as a recording instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import InvalidInputError
from ..io.campaign import CampaignData
from ..io.models import Campaign, CutEntry, FrfEntry, NominalModel, SignalsEntry
from ..io.signals import Recording
from ..model import Frf, ModalSet
from ..dynamics.modal_fit import synthesize_frf
from .coefficients import rigid_cut_forces


@dataclass(frozen=True)
class SyntheticCut:
    """One cut of a synthetic campaign (edge units, as in campaign.json).

    ``chatter_amplitude_n`` > 0 adds a sinusoid at ``chatter_frequency_hz`` growing over the cut.
    """

    id: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    feed_per_tooth_mm: float
    radial_depth_mm: float | None = None
    temperature_degc: float = 25.0
    label: str | None = "stable"
    chatter_frequency_hz: float | None = None
    chatter_amplitude_n: float = 0.0
    file_format: str = "csv"


@dataclass(frozen=True)
class SyntheticTruth:
    """What a synthetic campaign is made from.

    Parameters
    ----------
    modes : ModalSet
        Tool-point modes (SI).
    coefficients : ndarray, shape (6,)
        K_t, K_r, K_a [N/m²], K_te, K_re, K_ae [N/m] at ``reference_temperature``.
    exponent_b : float
        Temperature law exponent b; factor (T / T_ref)^(-b).
    reference_temperature : float
        [degC].
    diameter_mm, flutes : tool.
    """

    modes: ModalSet
    coefficients: np.ndarray
    exponent_b: float = 0.0
    reference_temperature: float = 25.0
    diameter_mm: float = 8.0
    flutes: int = 1
    frf_pairs: tuple[tuple[str, str], ...] = (("x", "x"), ("y", "y"))
    frf_band_hz: tuple[float, float, float] = (0.0, 5000.0, 2.5)
    frf_noise: float = 0.01
    frf_format: str = "csv"
    force_noise_n: float = 1.0
    drift_n_per_s: float = 20.0
    offset_n: float = 5.0
    sample_rate_hz: float = 25000.0
    revolutions: int = 60
    idle_revolutions: int = 6
    seed: int = 0
    cuts: tuple[SyntheticCut, ...] = field(default_factory=tuple)


def _mode_entry(modes: ModalSet, j: int) -> dict:
    d = modes.direction[j]
    axis = [k for k in range(3) if abs(d[k]) > 1 - 1e-12]
    direction = "xyz"[axis[0]] if axis else [float(v) for v in d]
    return {
        "frequency_hz": float(modes.omega_n[j] / (2 * np.pi)),
        "damping_ratio": float(modes.zeta[j]),
        "stiffness_n_per_m": float(modes.stiffness[j]),
        "direction": direction,
    }


def make_campaign(truth: SyntheticTruth, title: str = "synthetic campaign") -> CampaignData:
    """A complete campaign (wire model and data) made from ``truth``.

    Returns
    -------
    CampaignData
        Ready for :func:`~solver.io.write_campaign`.
    """
    rng = np.random.default_rng(truth.seed)
    K = np.asarray(truth.coefficients, dtype=float)
    system = spec.System.model_validate({
        "tool": {"diameter_mm": truth.diameter_mm, "flutes": truth.flutes},
        "cutting": {
            "kt_n_per_mm2": K[0] * 1e-6, "kr_n_per_mm2": K[1] * 1e-6, "ka_n_per_mm2": K[2] * 1e-6,
            "kte_n_per_mm": K[3] * 1e-3, "kre_n_per_mm": K[4] * 1e-3, "kae_n_per_mm": K[5] * 1e-3,
            "temperature_law": None if truth.exponent_b == 0 else {
                "scale_c_per_degc": 1.0 / truth.reference_temperature, "exponent_b": truth.exponent_b},
        },
        "machine": {"modes": [_mode_entry(truth.modes, j) for j in range(truth.modes.count)]},
    })
    operation = spec.Operation(
        radial_depth_mm=truth.diameter_mm, feed_per_tooth_mm=0.1, milling="down",
        workpiece_temperature_degc=truth.reference_temperature,
    )
    f0, f1, df = truth.frf_band_hz
    freq = np.arange(f0, f1 + df / 2, df)
    frf_entries, frfs = [], {}
    for e, r in truth.frf_pairs:
        g = synthesize_frf(truth.modes, freq, e, r)
        sigma = truth.frf_noise * float(np.abs(g).max()) / np.sqrt(2)
        g = g + sigma * (rng.standard_normal(freq.size) + 1j * rng.standard_normal(freq.size))
        fid = f"tcp_{r}{e}"
        ext = "uff" if truth.frf_format == "uff" else "csv"
        frf_entries.append(FrfEntry(id=fid, excitation=e, response=r, file=f"frf/{fid}.{ext}"))
        frfs[fid] = Frf(excitation=e, response=r, freq=freq, receptance=g)
    cut_entries, recordings = [], {}
    fs = truth.sample_rate_hz
    for c in truth.cuts:
        spindle = c.spindle_speed_rpm / 60.0
        n_cut = int(round(truth.revolutions * fs / spindle))
        n_idle = int(round(truth.idle_revolutions * fs / spindle))
        n = n_cut + 2 * n_idle
        t = np.arange(n) / fs
        ae = truth.diameter_mm if c.radial_depth_mm is None else c.radial_depth_mm
        ratio = min(ae / truth.diameter_mm, 1.0)
        entry, exit_ = np.arccos(2 * ratio - 1), np.pi
        factor = (c.temperature_degc / truth.reference_temperature) ** (-truth.exponent_b)
        F = rigid_cut_forces(t, spindle, truth.flutes, c.axial_depth_mm * 1e-3, c.feed_per_tooth_mm * 1e-3,
                             entry, exit_, K * factor)
        # the cutter enters over two revolutions and leaves likewise (radial engagement ramps)
        ramp = np.clip((np.arange(n) - n_idle) / (2 * fs / spindle), 0, 1) * np.clip(
            (n_idle + n_cut - np.arange(n)) / (2 * fs / spindle), 0, 1)
        F *= ramp
        if c.chatter_amplitude_n > 0 and c.chatter_frequency_hz:
            grow = ramp * np.minimum(1.0, np.arange(n) / max(n_idle + n_cut // 3, 1))
            ph = rng.uniform(0, 2 * np.pi, 3)
            for q, w in enumerate((1.0, 0.8, 0.2)):
                F[q] += w * c.chatter_amplitude_n * grow * np.sin(2 * np.pi * c.chatter_frequency_hz * t + ph[q])
        channels = {}
        for q, name in enumerate(("Fx_N", "Fy_N", "Fz_N")):
            drift = truth.offset_n * rng.uniform(-1, 1) + truth.drift_n_per_s * rng.uniform(-1, 1) * t
            channels[name] = F[q] + drift + truth.force_noise_n * rng.standard_normal(n)
        ext = {"csv": "csv", "hdf5": "h5", "tdms": "tdms"}[c.file_format]
        entry_sig = SignalsEntry(file=f"cuts/{c.id}.{ext}", sample_rate_hz=fs)
        cut_entries.append(CutEntry(
            id=c.id, spindle_speed_rpm=c.spindle_speed_rpm, axial_depth_mm=c.axial_depth_mm,
            radial_depth_mm=c.radial_depth_mm, feed_per_tooth_mm=c.feed_per_tooth_mm, milling="down",
            workpiece="block", workpiece_temperature_degc=c.temperature_degc, signals=entry_sig,
            label=c.label, chatter_frequency_hz=c.chatter_frequency_hz if c.label == "chatter" else None,
        ))
        recordings[c.id] = Recording(sample_rate=fs, channels=channels)
    camp = Campaign(
        title=title,
        model=NominalModel(system=system, operation=operation),
        workpieces={"block": {"description": "synthetic rigid block"}},
        frfs=frf_entries,
        cuts=cut_entries,
    )
    return CampaignData(campaign=camp, frfs=frfs, recordings=recordings)


def recording_from_simulation(
    result,
    idle_revolutions: float = 6.0,
    offset_n: float = 5.0,
    drift_n_per_s: float = 20.0,
    noise_n: float = 0.0,
    seed: int = 0,
) -> Recording:
    """A campaign recording of a simulated cut, framed as a dynamometer records it.

    The simulated forces (as its sensor model recorded them) are framed by idle time before and
    after the cut, and the charge amplifier's offset and linear drift run under the whole record,
    so that the recording goes through the same steady-window and baseline steps as a measured one.

    Parameters
    ----------
    result : solver.simulate.SimulationResult
        A simulated cut; ``result.force`` are the forces on the workpiece [N].
    idle_revolutions : float
        Tool out of the material before and after the cut [spindle revolutions].
    offset_n : float
        Largest amplifier offset; each channel draws one in [-offset_n, offset_n] [N].
    drift_n_per_s : float
        Largest amplifier drift; each channel draws one in [-drift_n_per_s, drift_n_per_s] [N/s].
    noise_n : float
        Standard deviation of white noise added over the whole record (idle part included) [N].
    seed : int
        Seed of the offsets, drifts and noise.

    Returns
    -------
    Recording
        Channels ``Fx_N``, ``Fy_N``, ``Fz_N`` at the simulation's sample rate.
    """
    fs = float(result.sample_rate)
    force = np.asarray(result.force, dtype=float)
    if force.ndim != 2 or force.shape[1] != 3:
        raise InvalidInputError("result.force", f"shape {force.shape}", "shape (n, 3): Fx, Fy, Fz")
    n_idle = int(round(idle_revolutions * fs / result.spindle_freq))
    n = force.shape[0] + 2 * n_idle
    t = np.arange(n) / fs
    rng = np.random.default_rng(seed)
    channels = {}
    for q, name in enumerate(("Fx_N", "Fy_N", "Fz_N")):
        x = np.zeros(n)
        x[n_idle: n_idle + force.shape[0]] = force[:, q]
        x += offset_n * rng.uniform(-1, 1) + drift_n_per_s * rng.uniform(-1, 1) * t
        if noise_n > 0:
            x += noise_n * rng.standard_normal(n)
        channels[name] = x
    return Recording(sample_rate=fs, channels=channels)


def multibody_campaign(
    truth, nominal, tool_body: str, tool_point, positions_mm: list[dict[str, float]],
    freq: np.ndarray, pairs=(("x", "x"), ("y", "y")), noise: float = 0.02, seed: int = 0,
    free: list[str] | None = None, title: str = "synthetic multi-body campaign",
) -> CampaignData:
    """A campaign of tool-point FRFs at several axis positions from a known multi-body machine.

    Parameters
    ----------
    truth, nominal : MultibodyModel
        The machine that gives the FRFs, and the one the campaign believes in (its
        ``machine_multibody``).
    tool_body : str
    tool_point : sequence of 3 float
        The tool point at the home position [m].
    positions_mm : list of dict
        Axis positions of the measurements [mm]; each gets one FRF per pair.
    freq : ndarray
        [Hz].
    pairs : sequence of (excitation, response)
    noise : float
        Relative complex Gaussian noise, H (1 + noise (n1 + i n2) / sqrt 2) [-].
    seed : int
    free : list of str, optional
        ``identify.free_joint_parameters``; None: the default (every joint parameter).
    title : str

    Returns
    -------
    CampaignData
    """
    from ..atlas.spec import MultibodySpec

    rng = np.random.default_rng(seed)
    entries, frfs = [], {}
    axis = {"x": 0, "y": 1, "z": 2}
    for k, pos in enumerate(positions_mm):
        H = truth.frf(tool_body, tool_point, freq, {a: v * 1e-3 for a, v in pos.items()})
        for exc, resp in pairs:
            h = H[:, axis[resp], axis[exc]]
            h = h * (1 + noise * (rng.standard_normal(h.size) + 1j * rng.standard_normal(h.size)) / np.sqrt(2))
            fid = f"p{k}_{resp}{exc}"
            entries.append(FrfEntry(id=fid, excitation=exc, response=resp, file=f"frf/{fid}.csv", axes_mm=pos))
            frfs[fid] = Frf(excitation=exc, response=resp, freq=np.asarray(freq, float), receptance=h)
    camp = Campaign(
        title=title, frfs=entries,
        machine_multibody=MultibodySpec.from_model(nominal, tool_body, tool_point),
        identify=None if free is None else {"free_joint_parameters": free},
    )
    return CampaignData(campaign=camp, frfs=frfs)
