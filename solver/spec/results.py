"""Wire models of the job results (``millstab.lobes-result/1``, ``millstab.simulation-result/1``)
and their construction from the SI results of the numerics."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from .. import model
from ._common import _Model


class BoundaryPoint(_Model):
    spindle_speed_rpm: float
    axial_depth_limit_mm: float | None = Field(
        description="Smallest unstable depth [mm]; null where stable up to max_axial_depth_mm."
    )
    chatter_frequency_hz: float | None
    bifurcation: Literal["hopf", "flip"] | None


class LobeCurve(_Model):
    lobe_number: int
    spindle_speed_rpm: list[float]
    axial_depth_mm: list[float]
    chatter_frequency_hz: list[float]


class SpectralMap(_Model):
    spindle_speed_rpm: list[float]
    axial_depth_mm: list[float]
    spectral_radius: list[list[float]] = Field(
        description="[speed][depth]; capped at 5.2e21 (e^50), which also stands for a map that overflowed")


class Provenance(_Model):
    """How a result was made (by the web service, or by the CLI for identifications and diagnoses),
    so that it can be rerun and compared."""

    millstab_version: str
    request_sha256: str = Field(description="SHA-256 of the request as canonical JSON (sorted keys, "
                                "separators ',' and ':', UTF-8).")
    settings: dict[str, str | int | float | bool | None] = Field(
        description="The request's top-level scalar settings (method, discretization, revolutions, ...).")
    elapsed_s: float = Field(description="Wall time from the job's start to its result [s].")
    workers: list[str] = Field(description="The workers that ran the job's chunks, in chunk order "
                               "(``cli@<host>`` for a CLI run).")
    job_id: str | None = Field(None, description="The service's job; null for a CLI run.")


class LobeResult(_Model):
    """A lobe result (``millstab.lobes-result/1``)."""

    format: Literal["millstab.lobes-result/1"] = "millstab.lobes-result/1"
    method: str
    boundary: list[BoundaryPoint]
    lobes: list[LobeCurve] | None = Field(None, description="Lobes per lobe number (zoa).")
    spectral_map: SpectralMap | None = None
    elapsed_s: float
    warnings: list[str] = Field(
        default_factory=list,
        description="What to know about the accuracy of this boundary (e.g. speeds where the "
        "discretization resolves the chatter vibration too coarsely).",
    )
    provenance: Provenance | None = Field(None, description="Set by the web service.")


def _opt(v: float, scale: float = 1.0) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v) * scale


def lobe_result_from(lobes: "model.StabilityLobes") -> LobeResult:
    """Wire form of a :class:`~solver.model.StabilityLobes`."""
    rpm = np.asarray(lobes.omega_spindle) * 60.0 / (2 * np.pi)
    pts = [
        BoundaryPoint(
            spindle_speed_rpm=float(n),
            axial_depth_limit_mm=_opt(a, 1e3),
            chatter_frequency_hz=_opt(f) if np.isfinite(a) else None,
            bifurcation=(b or None) if np.isfinite(a) else None,
        )
        for n, a, f, b in zip(rpm, lobes.depth_limit, lobes.chatter_freq, lobes.bifurcation)
    ]
    curves = None
    if lobes.lobes is not None:
        curves = [
            LobeCurve(
                lobe_number=int(c.lobe_number),
                spindle_speed_rpm=[float(v) for v in np.asarray(c.omega_spindle) * 60 / (2 * np.pi)],
                axial_depth_mm=[float(v) * 1e3 for v in c.depth],
                chatter_frequency_hz=[float(v) for v in c.chatter_freq],
            )
            for c in lobes.lobes
        ]
    smap = None
    if lobes.spectral_map is not None:
        m = lobes.spectral_map
        smap = SpectralMap(
            spindle_speed_rpm=[float(v) for v in np.asarray(m.omega_spindle) * 60 / (2 * np.pi)],
            axial_depth_mm=[float(v) * 1e3 for v in m.depth],
            spectral_radius=[[float(x) for x in row] for row in m.spectral_radius],
        )
    return LobeResult(
        method=lobes.method, boundary=pts, lobes=curves, spectral_map=smap,
        elapsed_s=float(lobes.elapsed), warnings=list(lobes.warnings),
    )


class SimulationIndicators(_Model):
    """Chatter indicators of a simulated cut."""

    sims_ratio: float = Field(
        description="Seed paper's criterion: largest non-forced over largest tooth-harmonic force "
        "amplitude [-]; above 0.10 is chatter."
    )
    once_per_tooth_growth: float = Field(
        description="Growth of the once-per-period deviations over the last quarter of the run "
        "relative to the quarter before [-]; above 0.95 (not dying out) is chatter."
    )
    once_per_tooth_multiplier: float = Field(
        description="That growth per forcing period, an estimate of the largest |Floquet "
        "multiplier| [-]."
    )
    force_chatter_frequency_hz: float | None = Field(
        None, description="Largest non-forced peak of the force spectrum [Hz]; null when stable."
    )


class SpectrumPeakOut(_Model):
    frequency_hz: float
    amplitude_n: float
    kind: Literal["tooth", "chatter"]


class ForceSpectrum(_Model):
    """Amplitude spectrum of the force channel that decides the ratio criterion (after the ramp)."""

    channel: Literal["Fx_N", "Fy_N"]
    frequency_hz: list[float]
    amplitude_n: list[float] = Field(description="Peak-preserving decimation of the spectrum [N].")
    peaks: list[SpectrumPeakOut]


class OncePerTooth(_Model):
    """Relative tool-workpiece displacement sampled once per forcing period."""

    period_s: float = Field(description="Tooth period, or a revolution with uneven pitch or runout [s].")
    x_m: list[float]
    y_m: list[float]


class SurfaceWallOut(_Model):
    name: Literal["y_minus", "y_plus"] = Field(
        description='"y_minus": the wall at y = -R (phi = pi); "y_plus": y = +R (phi = 0).'
    )
    deviation_um: list[list[float]] = Field(
        description="[slice][x] material left on the wall relative to nominal [um]; negative = gouge."
    )


class SurfaceMap(_Model):
    """The machined walls of the dexel model."""

    x_mm: list[float] = Field(description="Positions along the feed, workpiece frame [mm].")
    z_mm: list[float] = Field(description="Slice heights above the tool tip [mm].")
    walls: list[SurfaceWallOut]


class MeanForce(_Model):
    Fx_N: float
    Fy_N: float
    Fz_N: float


class SimulationResult(_Model):
    """A simulation result (``millstab.simulation-result/1``)."""

    format: Literal["millstab.simulation-result/1"] = "millstab.simulation-result/1"
    stable: bool
    chatter_frequency_hz: float | None = Field(
        description="Dominant non-forced frequency of the relative vibration [Hz]; null when stable."
    )
    indicators: SimulationIndicators
    sample_rate_hz: float
    signals: dict[str, list[float]] = Field(
        description="Recorded channels (forces on the workpiece, as a dynamometer under it measures)."
    )
    elapsed_s: float
    spindle_speed_rpm: float | None = None
    axial_depth_mm: float | None = None
    tooth_frequency_hz: float | None = None
    internal_step_s: float | None = None
    steps_per_revolution: int | None = None
    axial_slices: int | None = None
    mean_force_n: MeanForce | None = Field(None, description="Mean force on the workpiece after the ramp.")
    chip_thickness_per_flute_mm: list[list[float]] | None = Field(
        None, description="[flute][sample] uncut chip thickness (largest over the slices) [mm]."
    )
    once_per_tooth: OncePerTooth | None = None
    spectrum: ForceSpectrum | None = None
    surface: SurfaceMap | None = None
    diverged_at_s: float | None = Field(
        None, description="Time at which the simulated response diverged (the record stops there) [s]; "
        "null when it stayed bounded."
    )
    note: str | None = Field(None, description="Why the run stopped early (a diverged response), in words.")
    path_segments: "list[SimulationPathSegment] | None" = Field(
        None, description="With a toolpath: per update of the workpiece's modes, the tool's position, the "
        "wall's modes and the stretch's chatter indicators.")
    provenance: Provenance | None = Field(None, description="Set by the web service.")


#: most points of the spectrum and of the surface map along x in a result
MAX_SPECTRUM_POINTS = 4000
MAX_SURFACE_POINTS = 600


def _floats(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def _max_pool(freq: np.ndarray, amp: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    if amp.size <= n:
        return freq, amp
    k = int(math.ceil(amp.size / n))
    m = amp.size // k * k
    blocks = amp[:m].reshape(-1, k)
    i = np.argmax(blocks, axis=1) + np.arange(blocks.shape[0]) * k
    return freq[i], amp[i]


def simulation_result_from(result, record: list[str]) -> SimulationResult:
    """Wire form of a :class:`~solver.simulate.SimulationResult` with the ``record``ed
    channels."""
    rel_chip = result.chip_thickness * 1e3
    channels = {
        "Fx_N": lambda: result.force[:, 0],
        "Fy_N": lambda: result.force[:, 1],
        "Fz_N": lambda: result.force[:, 2],
        "chip_thickness_mm": lambda: rel_chip.max(axis=1),
        "x_m": lambda: result.tool_displacement[:, 0],
        "y_m": lambda: result.tool_displacement[:, 1],
        "workpiece_x_m": lambda: result.workpiece_displacement[:, 0],
        "workpiece_y_m": lambda: result.workpiece_displacement[:, 1],
        "temperature_degc": lambda: result.temperature,
    }
    signals = {name: _floats(channels[name]()) for name in dict.fromkeys(record)}
    f, a = _max_pool(result.spectrum_freq, result.spectrum_amplitude, MAX_SPECTRUM_POINTS)
    spectrum = ForceSpectrum(
        channel=f"{result.spectrum_channel}_N",
        frequency_hz=_floats(f),
        amplitude_n=_floats(a),
        peaks=[SpectrumPeakOut(frequency_hz=p.freq, amplitude_n=p.amplitude, kind=p.kind) for p in result.peaks],
    )
    surface = None
    if result.surface is not None:
        s = result.surface
        step = max(1, int(math.ceil(s.x.size / MAX_SURFACE_POINTS)))
        surface = SurfaceMap(
            x_mm=_floats(s.x[::step] * 1e3),
            z_mm=_floats(s.z * 1e3),
            walls=[
                SurfaceWallOut(name=w.name, deviation_um=[_floats(row[::step] * 1e6) for row in w.deviation])
                for w in s.walls
            ],
        )
    once = result.once_per_period
    return SimulationResult(
        stable=bool(result.stable),
        chatter_frequency_hz=_opt(result.chatter_freq),
        indicators=SimulationIndicators(
            sims_ratio=float(result.sims_ratio),
            once_per_tooth_growth=float(result.growth),
            once_per_tooth_multiplier=float(result.multiplier),
            force_chatter_frequency_hz=_opt(result.force_chatter_freq),
        ),
        sample_rate_hz=float(result.sample_rate),
        signals=signals,
        elapsed_s=float(result.elapsed),
        spindle_speed_rpm=float(result.spindle_speed * 60 / (2 * np.pi)),
        axial_depth_mm=float(result.depth * 1e3),
        tooth_frequency_hz=float(result.tooth_freq),
        internal_step_s=float(result.dt),
        steps_per_revolution=int(result.steps_per_rev),
        axial_slices=int(result.axial_slices),
        mean_force_n=MeanForce(
            Fx_N=float(result.mean_force[0]), Fy_N=float(result.mean_force[1]), Fz_N=float(result.mean_force[2])
        ),
        chip_thickness_per_flute_mm=[_floats(c) for c in rel_chip.T] if "chip_thickness_mm" in record else None,
        once_per_tooth=OncePerTooth(period_s=float(result.period), x_m=_floats(once[:, 0]), y_m=_floats(once[:, 1])),
        spectrum=spectrum,
        surface=surface,
        diverged_at_s=_opt(result.diverged_at),
        note=result.note,
    )
