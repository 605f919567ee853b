"""The coupled time-domain milling simulation (seed paper, section 3).

:func:`simulate_cut` runs in named steps: the force law and heat balance (:func:`force_law`), the
coupled modes (:func:`structure`), the angle bins, internal step and output sampling
(:func:`time_grid`), the initial surface and output buffers (:func:`memory`), the kernel
:func:`solver.kernels.simulate.simulate_steps` run in chunks so that progress is reported and a
run can be cancelled (:func:`run_kernel`), and the result: decimation, the sensor chain and the
chatter indicators (:func:`assemble_result`). See the kernel module for the model and its
conventions.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import signal as sps
from scipy.linalg import expm

from ..errors import InvalidInputError
from ..kernels import simulate as kern
from ..model import MillingSystem, ModalSet
from ..stability.problem import Progress
from .indicators import (
    SpectrumPeak,
    growth_indicator,
    spectrum_indicators,
    vibration_chatter_freq,
)
from .sensor import SensorModel, apply_sensor

_log = logging.getLogger(__name__)

#: internal steps per period of the highest mode (exact modal stepping; the limit is the coupling)
STEPS_PER_MODE_PERIOD = 50
#: smallest number of angle bins per revolution (resolution of the immersion window) [-]
MIN_STEPS_PER_REV = 360
#: largest number of internal steps of one run
MAX_STEPS = 400_000_000
#: largest number of output samples of one run
MAX_SAMPLES = 50_000_000
#: fewest output samples (times the oversampling) for the anti-aliasing decimation filter
DECIMATE_MIN = 64
#: largest axial slice spacing of the helix lag, when the slice count is chosen [rad]
SLICE_LAG = math.radians(1.0)
#: dexel spacing along the feed, as a fraction of the feed per tooth
DEXEL_PER_FEED = 16
#: most dexels along the feed per slice
MAX_DEXELS = 20_000
#: once-per-period deviations that do not decay at least this much between the last two
#: quarters of the run are chatter: growing, or saturated on a small limit cycle by the tool
#: leaving the cut (just above the limit the ratio criterion may still read below 0.10)
GROWTH_THRESHOLD = 0.95
#: once-per-period deviations below this fraction of the feed per tooth have converged
CONVERGED_FRACTION = 1e-8
#: a relative tool-workpiece displacement beyond this many tool radii has diverged: the tool
#: would have left the workpiece (or broken) long before, and the cut model no longer holds
DIVERGENCE_RADII = 1.0


@dataclass(frozen=True)
class ThermalModel:
    """Lumped heat balance of the workpiece: C dT/dt = eta P_cut - G (T - T_preheat).

    Parameters
    ----------
    heat_fraction : float
        Fraction eta of the cutting power that flows into the workpiece [-].
    heat_capacity : float
        Heat capacity C of the workpiece [J/K].
    conductance : float
        Conductance G to the preheat temperature (clamping, heating plate, air) [W/K].
    """

    heat_fraction: float
    heat_capacity: float
    conductance: float


@dataclass(frozen=True)
class SurfaceWall:
    """A machined wall of the dexel model.

    Parameters
    ----------
    name : str
        ``"y_minus"`` (the wall at y = -R, generated at phi = pi) or ``"y_plus"`` (y = +R, phi = 0).
    deviation : ndarray, shape (nz, nd)
        Material left on the wall relative to the nominal wall, per slice and dexel [m]: positive
        where the tool left material (undercut), negative where it gouged.
    """

    name: str
    deviation: np.ndarray


@dataclass(frozen=True)
class DexelSurface:
    """The walls left by the cut, as dexel heights.

    Parameters
    ----------
    x : ndarray, shape (nd,)
        Dexel positions along the feed, in the workpiece frame [m].
    z : ndarray, shape (nz,)
        Height of each axial slice above the tool tip [m].
    walls : tuple of SurfaceWall
        The finished walls of the cut (the side(s) of the immersion that reach phi = 0 or pi).
    """

    x: np.ndarray
    z: np.ndarray
    walls: tuple[SurfaceWall, ...]


@dataclass(frozen=True)
class SimulationResult:
    """A simulated cut.

    Parameters
    ----------
    spindle_speed : float
        [rad/s].
    depth : float
        Axial depth of cut [m].
    sample_rate : float
        Output sampling rate [Hz].
    time : ndarray, shape (n,)
        Output sample times [s].
    force : ndarray, shape (n, 3)
        Fx, Fy, Fz on the workpiece as the sensor records them [N] (the true force without a
        sensor).
    force_true : ndarray, shape (n, 3)
        Fx, Fy, Fz on the workpiece, before the sensor [N].
    tool_displacement, workpiece_displacement : ndarray, shape (n, 3)
        Displacement of the tool point and of the workpiece at the cut point [m].
    chip_thickness : ndarray, shape (n, flutes)
        Uncut chip thickness of each flute (the largest over its slices) [m].
    temperature : ndarray, shape (n,)
        Workpiece temperature at the cutting edge [degC].
    once_per_period : ndarray, shape (p, 3)
        Relative tool-workpiece displacement sampled once per forcing period [m].
    period : float
        Forcing period: the tooth period, or a revolution with uneven pitch or runout [s].
    tooth_freq, spindle_freq : float
        Tooth-passing and spindle frequency [Hz].
    ramp_time : float
        Time over which the feed builds up (soft entry) [s].
    stable : bool
        The cut is stable: ratio criterion at most 0.10 and the once-per-period deviations dying
        out (growth at most 0.95, or below the convergence floor).
    sims_ratio : float
        The seed paper's ratio criterion on the recorded force [-].
    chatter_freq : float
        Chatter frequency: the largest non-forced peak of the relative tool-workpiece vibration
        [Hz] (NaN for a stable cut).
    force_chatter_freq : float
        The largest non-forced peak of the force spectrum [Hz] (NaN for a stable cut); with a
        strongly modulated chip this may be a companion f_c + k f_tooth of the chatter frequency.
    growth : float
        RMS of the once-per-period deviations over the last quarter of the run over that of the
        quarter before [-].
    multiplier : float
        Growth per forcing period implied by ``growth`` (an estimate of |mu|) [-].
    spectrum_channel : str
        Channel of the spectrum (``"Fx"`` or ``"Fy"``, the one with the larger ratio).
    spectrum_freq, spectrum_amplitude : ndarray
        Amplitude spectrum of that channel after the ramp [Hz], [N].
    peaks : tuple of SpectrumPeak
        Tooth harmonics and chatter peaks of that spectrum.
    mean_force : ndarray, shape (3,)
        Mean force on the workpiece after the ramp [N].
    surface : DexelSurface or None
        The machined walls (``surface="dexel"``).
    dt : float
        Internal step [s].
    steps_per_rev : int
        Internal steps (angle bins) per revolution.
    axial_slices : int
        Axial slices.
    elapsed : float
        Wall time [s].
    diverged_at : float or None
        Time at which the relative displacement grew past ``DIVERGENCE_RADII`` tool radii [s]; the
        record stops just before it. None when the response stayed bounded.
    note : str or None
        Why the run stopped early (a diverged response), in words.
    """

    spindle_speed: float
    depth: float
    sample_rate: float
    time: np.ndarray
    force: np.ndarray
    force_true: np.ndarray
    tool_displacement: np.ndarray
    workpiece_displacement: np.ndarray
    chip_thickness: np.ndarray
    temperature: np.ndarray
    once_per_period: np.ndarray
    period: float
    tooth_freq: float
    spindle_freq: float
    ramp_time: float
    stable: bool
    sims_ratio: float
    chatter_freq: float
    force_chatter_freq: float
    growth: float
    multiplier: float
    spectrum_channel: str
    spectrum_freq: np.ndarray
    spectrum_amplitude: np.ndarray
    peaks: tuple[SpectrumPeak, ...]
    mean_force: np.ndarray
    surface: DexelSurface | None
    dt: float
    steps_per_rev: int
    axial_slices: int
    elapsed: float
    diverged_at: float | None = None
    note: str | None = None


def modal_step(modes: ModalSet, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact first-order-hold step matrices of each mode (Nigam & Jennings 1969).

    For m q'' + c q' + k q = f(t) with f linear over [0, dt]: [q, q']_1 = Phi [q, q']_0 +
    G0 f_0 + G1 f_1, from the exponential of the augmented system [[A, B, 0], [0, 0, 1], [0, 0, 0]].

    Parameters
    ----------
    modes : ModalSet
        The modes.
    dt : float
        Step [s].

    Returns
    -------
    Phi : ndarray, shape (n, 2, 2)
    G0, G1 : ndarray, shape (n, 2)
    """
    n = modes.count
    Phi = np.zeros((n, 2, 2))
    G0 = np.zeros((n, 2))
    G1 = np.zeros((n, 2))
    mass = modes.mass
    for i in range(n):
        w, z = modes.omega_n[i], modes.zeta[i]
        M = np.zeros((4, 4))
        M[0, 1] = 1.0
        M[1, 0] = -w * w
        M[1, 1] = -2 * z * w
        M[1, 2] = 1.0 / mass[i]
        M[2, 3] = 1.0
        E = expm(M * dt)
        Phi[i] = E[:2, :2]
        G1[i] = E[:2, 3] / dt
        G0[i] = E[:2, 2] - G1[i]
    return Phi, G0, G1


def _check(name: str, value: float, ok: bool, expected: str) -> None:
    if not ok:
        raise InvalidInputError(name, value, expected)


@dataclass(frozen=True)
class ForceLaw:
    """The cutting law and the heat balance as the kernel takes them (SI).

    Parameters
    ----------
    coef : ndarray, shape (6,)
        K_t, K_r, K_a [N/m^2], K_te, K_re, K_ae [N/m].
    temp_c, temp_b : float
        Temperature law (c T)^(-b) of the seed paper's eq. (9); b = 0 without one.
    process_damping : float
        Process damping coefficient [N/m].
    cutting_speed : float
        Cutting speed R Omega [m/s].
    preheat : float
        Workpiece temperature before the cut [degC].
    heat_fraction, heat_capacity, conductance : float
        Lumped heat balance (:class:`ThermalModel`); a zero fraction keeps the preheat temperature.
    """

    coef: np.ndarray
    temp_c: float
    temp_b: float
    process_damping: float
    cutting_speed: float
    preheat: float
    heat_fraction: float
    heat_capacity: float
    conductance: float


@dataclass(frozen=True)
class Structure:
    """The modes the cut couples: the machine's (tool side) and the workpiece's.

    Parameters
    ----------
    modes : ModalSet
        Machine modes, then workpiece modes.
    side : ndarray, shape (n,)
        +1 for a tool mode, -1 for a workpiece mode.
    """

    modes: ModalSet
    side: np.ndarray

    @property
    def highest_freq(self) -> float:
        """Highest natural frequency [Hz] (0 without modes)."""
        return float(self.modes.omega_n.max()) / (2 * np.pi) if self.modes.count else 0.0


@dataclass(frozen=True)
class TimeGrid:
    """Angle bins, internal step, axial slices, output sampling and feed of one run (SI).

    Parameters
    ----------
    omega, spindle_freq, tooth_freq : float
        Spindle speed [rad/s], spindle and tooth frequency [Hz].
    radius : float
        Tool radius [m].
    steps_per_rev : int
        Angle bins (internal steps) per revolution S.
    dtheta, dt : float
        Bin [rad] and internal step [s].
    n_steps : int
        Internal steps of the run.
    duration : float
        Length of the run [s].
    sample_rate : float
        Output rate [Hz].
    n_out, over, n_fine : int
        Output samples, oversampling of the recorded force before the anti-aliasing decimation,
        and recorded (fine) samples.
    ramp_time : float
        Time over which the feed builds up [s].
    steady0 : int
        First output sample after the ramp.
    feed_speed : float
        Feed speed after the ramp [m/s].
    flute_offset : ndarray of int64, shape (nf,)
        Angular position of each flute in bins.
    flute_radius : ndarray, shape (nf,)
        Edge radius of each flute, runout included [m].
    uniform : bool
        Even pitch and no runout: the forcing period is the tooth period.
    period_steps : int
        Steps per forcing period.
    slices : int
        Axial slices nz.
    slice_width : float
        Slice thickness [m].
    slice_z : ndarray, shape (nz,)
        Height of each slice above the tool tip [m].
    window, sinphi, cosphi : ndarray, shape (nz, S)
        Share of each bin inside the immersion, and the sine and cosine of its angle.
    entry, exit : float
        Immersion angles [rad].
    """

    omega: float
    spindle_freq: float
    tooth_freq: float
    radius: float
    steps_per_rev: int
    dtheta: float
    dt: float
    n_steps: int
    duration: float
    sample_rate: float
    n_out: int
    over: int
    n_fine: int
    ramp_time: float
    steady0: int
    feed_speed: float
    flute_offset: np.ndarray
    flute_radius: np.ndarray
    uniform: bool
    period_steps: int
    slices: int
    slice_width: float
    slice_z: np.ndarray
    window: np.ndarray
    sinphi: np.ndarray
    cosphi: np.ndarray
    entry: float
    exit: float


@dataclass
class Memory:
    """Everything the kernel carries from one step to the next, and the output buffers.

    ``surf`` is the angular surface memory (the delay history of the chip), ``z`` the modal
    displacements and velocities, ``state`` the temperature, the current force and the last
    output values, ``ymin``/``ymax``/``tipx``/``tipy`` the dexel walls and the edge tips;
    ``wp_offset`` a quasi-static workpiece displacement (thermal expansion) [m] and ``energy``
    the cutting energy so far [J].
    """

    surf: np.ndarray
    z: np.ndarray
    state: np.ndarray
    wp_offset: np.ndarray
    energy: np.ndarray
    dexel_on: bool
    x0: float
    dx: float
    ymin: np.ndarray
    ymax: np.ndarray
    tipx: np.ndarray
    tipy: np.ndarray
    out_force: np.ndarray
    out_tool: np.ndarray
    out_wp: np.ndarray
    out_chip: np.ndarray
    out_temp: np.ndarray
    out_idx: np.ndarray
    once: np.ndarray


@dataclass(frozen=True)
class KernelRun:
    """What the kernel produced: the valid recorded samples and once-per-period points."""

    n_fine: int
    once: np.ndarray
    diverged_at: float | None


def _validate(system, spindle_speed, depth, revolutions, sample_rate, surface, axial_slices,
              steps_per_tooth, ramp_revolutions, thermal) -> None:
    """Raise :class:`InvalidInputError` naming the first argument out of range."""
    cut = system.cut
    if cut is None:
        raise InvalidInputError("operation", None, "an operation (the cut)")
    if system.workpiece_fe is not None:
        raise ValueError("the finite-element workpiece is not reduced to modes: build the system "
                         "with solver.dynamics.build.assemble_system")
    _check("spindle_speed", spindle_speed, math.isfinite(spindle_speed) and spindle_speed > 0, "> 0 rad/s")
    _check("axial_depth", depth, math.isfinite(depth) and depth > 0, "> 0 m")
    _check("revolutions", revolutions, int(revolutions) == revolutions and revolutions >= 1, "an integer >= 1")
    _check("sample_rate", sample_rate, math.isfinite(sample_rate) and sample_rate > 0, "> 0 Hz")
    _check("surface_model", surface, surface in ("dexel", "angular"), '"dexel" or "angular"')
    if axial_slices is not None:
        _check("axial_slices", axial_slices, int(axial_slices) == axial_slices and 1 <= axial_slices <= 1000,
               "an integer in [1, 1000]")
    if steps_per_tooth is not None:
        _check("steps_per_tooth", steps_per_tooth, int(steps_per_tooth) == steps_per_tooth and steps_per_tooth >= 4,
               "an integer >= 4")
    if ramp_revolutions is not None:
        _check("ramp_revolutions", ramp_revolutions,
               math.isfinite(ramp_revolutions) and 0 <= ramp_revolutions < revolutions,
               f"in [0, revolutions = {revolutions})")
    law = system.law
    T0 = float(cut.temperature)
    if law.temp_b is not None and law.temp_c is not None and law.temp_c * T0 <= 0:
        raise InvalidInputError("workpiece_temperature", T0, "> 0 degC with a temperature law")
    if thermal is not None:
        _check("thermal.heat_fraction", thermal.heat_fraction, 0 <= thermal.heat_fraction <= 1, "in [0, 1]")
        _check("thermal.heat_capacity", thermal.heat_capacity, thermal.heat_capacity > 0, "> 0 J/K")
        _check("thermal.conductance", thermal.conductance, thermal.conductance >= 0, ">= 0 W/K")


def force_law(system: MillingSystem, spindle_speed: float, thermal: ThermalModel | None) -> ForceLaw:
    """The cutting law, process damping and heat balance of a system at a spindle speed [rad/s]."""
    law = system.law
    has_law = law.temp_b is not None and law.temp_c is not None and law.temp_b > 0
    eta, heat_cap, cond = (0.0, 1.0, 0.0) if thermal is None else (
        float(thermal.heat_fraction), float(thermal.heat_capacity), float(thermal.conductance))
    return ForceLaw(
        coef=np.array([law.K_t, law.K_r, law.K_a, law.K_te, law.K_re, law.K_ae], dtype=float),
        temp_c=float(law.temp_c) if has_law else 1.0,
        temp_b=float(law.temp_b) if has_law else 0.0,
        process_damping=float(law.process_damping or 0.0),
        cutting_speed=0.5 * system.tool.diameter * float(spindle_speed),
        preheat=float(system.cut.temperature),
        heat_fraction=eta, heat_capacity=heat_cap, conductance=cond,
    )


def structure(machine: ModalSet, workpiece: ModalSet | None) -> Structure:
    """The coupled modes: the machine's (tool side) then the workpiece's."""
    wp = workpiece if workpiece is not None else ModalSet.concatenate()
    return Structure(modes=ModalSet.concatenate(machine, wp),
                     side=np.concatenate([np.ones(machine.count), -np.ones(wp.count)]))


def time_grid(
    system: MillingSystem,
    spindle_speed: float,
    depth: float,
    revolutions: int,
    sample_rate: float,
    highest_freq: float,
    steps_per_tooth: int | None,
    axial_slices: int | None,
    ramp_revolutions: float | None,
) -> TimeGrid:
    """The angle bins, internal step, slices and output sampling of a run.

    ``highest_freq`` [Hz] is that of the highest mode the run meets: the default step resolves
    it with :data:`STEPS_PER_MODE_PERIOD` steps per period, and the immersion window with at
    least :data:`MIN_STEPS_PER_REV` bins per revolution.
    """
    tool, cut = system.tool, system.cut
    nf = tool.flutes
    R = 0.5 * tool.diameter
    omega = float(spindle_speed)
    spindle_freq = omega / (2 * np.pi)
    tooth_freq = nf * spindle_freq
    if steps_per_tooth is None:
        steps_per_tooth = max(math.ceil(MIN_STEPS_PER_REV / nf),
                              math.ceil(STEPS_PER_MODE_PERIOD * highest_freq / tooth_freq))
    S = int(steps_per_tooth) * nf
    dtheta = 2 * np.pi / S
    dt = dtheta / omega
    n_steps = int(revolutions) * S
    if n_steps > MAX_STEPS:
        raise InvalidInputError("revolutions", revolutions,
                                f"at most {MAX_STEPS // S} revolutions with {S} steps per revolution")
    duration = n_steps * dt
    n_out = int(math.floor(duration * sample_rate + 1e-9)) + 1
    # forces are recorded at `over` times the output rate and low-passed before decimation, as an
    # acquisition board's anti-aliasing filter does: the harmonics of an interrupted cut reach far
    # above the Nyquist frequency and would fold onto non-harmonic (chatter) frequencies
    over = max(1, math.ceil(1.0 / (dt * sample_rate)))
    n_fine = int(math.floor(duration * sample_rate * over + 1e-9)) + 1
    if n_fine > MAX_SAMPLES:
        raise InvalidInputError("sample_rate", sample_rate, f"at most {MAX_SAMPLES} samples per run")
    ramp_revs = 0.1 * revolutions if ramp_revolutions is None else float(ramp_revolutions)
    ramp_t = ramp_revs * 2 * np.pi / omega
    steady0 = int(math.ceil(ramp_t * sample_rate))
    if n_out - steady0 < 64:
        raise InvalidInputError("revolutions", revolutions,
                                "enough revolutions for 64 output samples after the feed ramp")

    # flutes: position in bins (uneven pitch rounded to the step), edge radius with runout;
    # flute j lags flute 1 by flute_angles[j] (it cuts pitch[j-1] / Omega after flute j-1); the
    # runout angle is measured in the same sense, so flute_radius needs no sign change
    angles = tool.flute_angles
    flute_offset = np.rint(-angles / dtheta).astype(np.int64) % S
    flute_radius = R + tool.runout * np.cos(angles - tool.runout_angle)
    uniform = tool.uniform_pitch and tool.runout == 0.0

    # axial slices and the angle of every bin of every slice (helix lag psi = z tan(beta) / R)
    if axial_slices is None:
        lag = depth * math.tan(tool.helix) / R
        axial_slices = 1 if lag == 0 else int(min(64, max(2, math.ceil(lag / SLICE_LAG))))
    nz = int(axial_slices)
    db = depth / nz
    zc = (np.arange(nz) + 0.5) * db
    psi = zc * math.tan(tool.helix) / R
    phi = np.mod(np.arange(S)[None, :] * dtheta - psi[:, None], 2 * np.pi)
    entry, exit_ = cut.immersion_angles(tool.diameter)
    return TimeGrid(
        omega=omega, spindle_freq=spindle_freq, tooth_freq=tooth_freq, radius=R, steps_per_rev=S,
        dtheta=dtheta, dt=dt, n_steps=n_steps, duration=duration, sample_rate=float(sample_rate),
        n_out=n_out, over=over, n_fine=n_fine, ramp_time=ramp_t, steady0=steady0,
        feed_speed=cut.feed_per_tooth * tooth_freq, flute_offset=flute_offset, flute_radius=flute_radius,
        uniform=uniform, period_steps=S // nf if uniform else S, slices=nz, slice_width=db, slice_z=zc,
        window=np.ascontiguousarray(_window_weights(phi, dtheta, entry, exit_)),
        sinphi=np.ascontiguousarray(np.sin(phi)), cosphi=np.ascontiguousarray(np.cos(phi)),
        entry=entry, exit=exit_,
    )


def memory(grid: TimeGrid, system: MillingSystem, n_modes: int, surface: str) -> Memory:
    """The initial state and the output buffers of a run.

    The initial surface is the last pass before t = 0, made by the previous flute on a rigid
    path; the modes start at rest.
    """
    S, dt, nf, nz = grid.steps_per_rev, grid.dt, system.tool.flutes, grid.slices
    feed_v, ramp_t, R = grid.feed_speed, grid.ramp_time, grid.radius
    flute_offset = grid.flute_offset
    arrival = (np.arange(S)[:, None] - flute_offset[None, :]) % S  # (S, nf) first arrival step
    last = np.argmax(arrival, axis=1)
    t_prev = (arrival[np.arange(S), last] - S) * dt
    cx_prev = np.array([kern.feed_position(t, feed_v, ramp_t) for t in t_prev]) if ramp_t > 0 else feed_v * t_prev
    surf = np.ascontiguousarray(grid.flute_radius[last][None, :] + cx_prev[None, :] * grid.sinphi)

    dexel_on = surface == "dexel"
    x_end = kern.feed_position(grid.duration, feed_v, ramp_t)
    if dexel_on:
        dx = system.cut.feed_per_tooth / DEXEL_PER_FEED
        x0 = -0.5 * R
        nd = int(math.ceil((x_end + R - x0) / dx)) + 1
        if nd > MAX_DEXELS:
            dx = (x_end + R - x0) / (MAX_DEXELS - 1)
            nd = MAX_DEXELS
    else:
        dx, x0, nd = 1.0, 0.0, 1

    state = np.zeros(5 + 10 + nf)
    state[0] = float(system.cut.temperature)
    n_fine = grid.n_fine
    return Memory(
        surf=surf, z=np.zeros((n_modes, 2)), state=state, wp_offset=np.zeros(3), energy=np.zeros(1),
        dexel_on=dexel_on, x0=x0, dx=dx,
        ymin=np.full((nz, nd), np.inf), ymax=np.full((nz, nd), -np.inf),
        tipx=np.zeros((nz, nf)), tipy=np.zeros((nz, nf)),
        out_force=np.zeros((n_fine, 3)), out_tool=np.zeros((n_fine, 3)), out_wp=np.zeros((n_fine, 3)),
        out_chip=np.zeros((n_fine, nf)), out_temp=np.zeros(n_fine), out_idx=np.zeros(1, dtype=np.int64),
        once=np.zeros((grid.n_steps // grid.period_steps + 1, 3)),
    )


def run_kernel(
    grid: TimeGrid,
    law: ForceLaw,
    structure: Structure,
    mem: Memory,
    n_start: int = 0,
    n_stop: int | None = None,
    progress: Progress | None = None,
) -> KernelRun | None:
    """Advance the cut over steps [n_start, n_stop) with one set of modes, in chunks.

    The state carries over in ``mem``, so consecutive calls (with the same or other modes) make
    one run. Returns None while the response stays bounded, else where it diverged.
    """
    n_stop = grid.n_steps if n_stop is None else n_stop
    modes, side = structure.modes, structure.side
    Phi, G0, G1 = modal_step(modes, grid.dt)
    mdir = np.ascontiguousarray(modes.direction, dtype=float).reshape(modes.count, 3)
    S, dt = grid.steps_per_rev, grid.dt
    out_dt = 1.0 / (grid.sample_rate * grid.over)
    chunk = max(20_000, grid.n_steps // 50)
    bound = DIVERGENCE_RADII * grid.radius
    n0 = n_start
    while n0 < n_stop:
        n1 = min(n_stop, n0 + chunk)
        k0 = int(mem.out_idx[0])
        status = kern.simulate_steps(
            n0, n1, dt, S, grid.flute_offset, grid.flute_radius, grid.sinphi, grid.cosphi, grid.window,
            mem.surf, grid.slice_width, law.coef,
            law.temp_c, law.temp_b, law.process_damping, law.cutting_speed, grid.feed_speed, grid.ramp_time,
            Phi, G0, G1, mdir, side,
            law.preheat, law.heat_fraction, law.heat_capacity, law.conductance,
            mem.z, mem.state, mem.wp_offset, mem.energy,
            mem.dexel_on, mem.x0, mem.dx, mem.ymin, mem.ymax, mem.tipx, mem.tipy,
            out_dt, mem.out_force, mem.out_tool, mem.out_wp, mem.out_chip, mem.out_temp, mem.out_idx,
            grid.period_steps, mem.once,
        )
        k1 = int(mem.out_idx[0])
        first_bad = _first_unbounded(mem.out_tool[k0:k1] - mem.out_wp[k0:k1], bound)
        if status != kern.OK or first_bad is not None:
            # keep the record up to the last sample within the bound; the kernel stops at the
            # first non-finite state, whose sample it has not written
            n_fine = k0 + (first_bad if first_bad is not None else k1 - k0)
            diverged_at = n_fine / (grid.sample_rate * grid.over)
            n_valid_periods = min(mem.once.shape[0], int(diverged_at / (grid.period_steps * dt)) + 1)
            return KernelRun(n_fine=n_fine, once=mem.once[:n_valid_periods], diverged_at=diverged_at)
        n0 = n1
        if progress is not None:
            progress(0.95 * n0 / grid.n_steps)
    return None


@dataclass(frozen=True)
class Record:
    """The output signals at the output rate (the force low-passed before decimation)."""

    n_out: int
    steady0: int
    force: np.ndarray
    tool: np.ndarray
    workpiece: np.ndarray
    chip: np.ndarray
    temperature: np.ndarray


def decimate(grid: TimeGrid, mem: Memory, n_fine: int, diverged: bool) -> Record:
    """The recorded signals at the output rate."""
    over, steady0 = grid.over, grid.steady0
    if over > 1 and (not diverged or n_fine > DECIMATE_MIN * over):
        force = sps.decimate(mem.out_force[:n_fine], over, ftype="fir", axis=0, zero_phase=True)
    else:
        force = mem.out_force[:n_fine:over]
    n_out = min(grid.n_out, force.shape[0], -(-n_fine // over))
    force = np.ascontiguousarray(force[:n_out])
    # displacement, chip and temperature are smooth or must stay non-negative: point-sampled
    if n_out - steady0 < 64:
        steady0 = 0  # a diverged run that stopped during the feed ramp: judge all of it
    return Record(
        n_out=n_out, steady0=steady0, force=force,
        tool=mem.out_tool[:n_fine:over][:n_out], workpiece=mem.out_wp[:n_fine:over][:n_out],
        chip=mem.out_chip[:n_fine:over][:n_out], temperature=mem.out_temp[:n_fine:over][:n_out],
    )


def record_sensor(record: Record, sample_rate: float, sensor: SensorModel | None) -> np.ndarray:
    """The force as the sensor chain records it (the true force without a sensor)."""
    return record.force if sensor is None else apply_sensor(record.force, sample_rate, sensor)


@dataclass(frozen=True)
class Verdict:
    """The chatter indicators of a record."""

    stable: bool
    spectrum: object
    growth: object
    chatter_freq: float


def judge(grid: TimeGrid, recorded: np.ndarray, record: Record, once: np.ndarray, feed_per_tooth: float,
          diverged: bool) -> Verdict:
    """Ratio criterion, once-per-period growth and the chatter frequency of a record."""
    steady0 = record.steady0
    forcing = grid.spindle_freq if not grid.uniform else grid.tooth_freq
    spec_ind = spectrum_indicators(recorded[steady0:, :2], grid.sample_rate, grid.tooth_freq, forcing)
    first_period = int(math.ceil(grid.ramp_time / (grid.period_steps * grid.dt))) if not diverged else 0
    grow = growth_indicator(once[first_period:, :2], CONVERGED_FRACTION * feed_per_tooth)
    growing = grow.growth > GROWTH_THRESHOLD and grow.late_rms > grow.floor
    stable = bool(spec_ind.ratio <= 0.10 and not growing and not diverged)
    rel = record.tool[steady0:, :2] - record.workpiece[steady0:, :2]
    if growing and spec_ind.ratio <= 0.10:
        rel = rel[rel.shape[0] // 2 :]  # growing chatter: judge where it has grown
    vib_freq = vibration_chatter_freq(rel, grid.sample_rate, grid.tooth_freq, forcing)
    if not math.isfinite(vib_freq) and diverged:
        vib_freq = spec_ind.chatter_freq
    return Verdict(stable=stable, spectrum=spec_ind, growth=grow, chatter_freq=vib_freq)


def machined_surface(grid: TimeGrid, mem: Memory) -> DexelSurface:
    """The finished walls of the dexel model: only dexels that a flute passed over at phi = 0 or
    pi during the run hold a finished wall."""
    rev = 2 * np.pi / grid.omega
    feed_v, ramp_t = grid.feed_speed, grid.ramp_time
    x_range = (kern.feed_position(rev, feed_v, ramp_t), kern.feed_position(grid.duration - 2 * rev, feed_v, ramp_t))
    entry, exit_ = grid.entry, grid.exit
    return _walls(mem.ymin, mem.ymax, mem.x0, mem.dx, grid.slice_z, grid.radius, x_range, window_has=(
        bool(grid.window.any() and _in_window(np.pi, entry, exit_)),
        bool(_in_window(0.0, entry, exit_) or _in_window(2 * np.pi, entry, exit_))))


def divergence_note(grid: TimeGrid, diverged_at: float, depth: float) -> str:
    """Why a diverged run stopped, in words (and logged)."""
    bound = DIVERGENCE_RADII * grid.radius
    _log.info("simulation diverged", extra={"diverged_at_s": diverged_at, "duration_s": grid.duration,
                                            "axial_depth_m": float(depth)})
    return (f"the simulated response diverged: the relative tool-workpiece displacement grew "
            f"past {DIVERGENCE_RADII:g} tool radius ({bound * 1e3:g} mm) at t = "
            f"{diverged_at:.6g} s of {grid.duration:.6g} s; the record stops there and no surface is "
            f"given. The cut is far beyond its stability limit.")


def simulate_cut(
    system: MillingSystem,
    spindle_speed: float,
    depth: float,
    revolutions: int = 200,
    sample_rate: float = 50_000.0,
    *,
    surface: str = "dexel",
    axial_slices: int | None = None,
    steps_per_tooth: int | None = None,
    ramp_revolutions: float | None = None,
    sensor: SensorModel | None = None,
    thermal: ThermalModel | None = None,
    progress: Progress | None = None,
) -> SimulationResult:
    """Simulate a cut in the time domain: surface, chip, forces, vibration, heat, indicators.

    Parameters
    ----------
    system : MillingSystem
        Tool, law, machine and workpiece modes and the cut (``system.cut``). With no machine and
        no workpiece modes the cut is rigid.
    spindle_speed : float
        Spindle speed [rad/s].
    depth : float
        Axial depth of cut [m].
    revolutions : int
        Spindle revolutions simulated [-].
    sample_rate : float
        Output sampling rate [Hz].
    surface : str
        ``"dexel"`` keeps the machined walls for a surface map; ``"angular"`` keeps only the
        angular surface memory the chip thickness needs (faster).
    axial_slices : int, optional
        Axial slices; default one without helix, else slices 1 deg of helix lag apart (at most 64).
    steps_per_tooth : int, optional
        Internal steps per tooth period; default from the highest mode (50 steps per period) and
        at least 360 steps per revolution.
    ramp_revolutions : float, optional
        Revolutions over which the feed builds up from zero (soft entry); default a tenth of the
        run, the part the ratio criterion discards anyway. 0 starts at full feed on a surface left
        by a rigid tool.
    sensor : SensorModel, optional
        Dynamometer model applied to the recorded forces.
    thermal : ThermalModel, optional
        Self-heating of the workpiece; default none (the workpiece stays at its preheat
        temperature).
    progress : callable, optional
        Called with the fraction done; may raise :class:`~solver.errors.Cancelled`.

    Returns
    -------
    SimulationResult
    """
    t_start = time.perf_counter()
    _validate(system, spindle_speed, depth, revolutions, sample_rate, surface, axial_slices,
              steps_per_tooth, ramp_revolutions, thermal)
    law = force_law(system, spindle_speed, thermal)
    modes = structure(system.machine, system.workpiece)
    grid = time_grid(system, spindle_speed, depth, revolutions, sample_rate, modes.highest_freq,
                     steps_per_tooth, axial_slices, ramp_revolutions)
    mem = memory(grid, system, modes.modes.count, surface)
    run = run_kernel(grid, law, modes, mem, progress=progress)
    if run is None:
        run = KernelRun(n_fine=int(mem.out_idx[0]), once=mem.once, diverged_at=None)
    return assemble_result(grid, mem, run, system, depth, sensor, t_start, progress)


def assemble_result(grid: TimeGrid, mem: Memory, run: KernelRun, system: MillingSystem, depth: float,
                    sensor: SensorModel | None, t_start: float, progress: Progress | None) -> SimulationResult:
    """The result of a run: the record at the output rate, the sensor chain, the indicators and
    the machined surface."""
    diverged = run.diverged_at is not None
    note = None if not diverged else divergence_note(grid, run.diverged_at, depth)
    rec = decimate(grid, mem, run.n_fine, diverged)
    recorded = record_sensor(rec, grid.sample_rate, sensor)
    verdict = judge(grid, recorded, rec, run.once, system.cut.feed_per_tooth, diverged)
    spec_ind, grow, stable = verdict.spectrum, verdict.growth, verdict.stable
    surface_out = machined_surface(grid, mem) if mem.dexel_on and not diverged else None
    if progress is not None:
        progress(1.0)
    return SimulationResult(
        spindle_speed=grid.omega,
        depth=float(depth),
        sample_rate=grid.sample_rate,
        time=np.arange(rec.n_out) / grid.sample_rate,
        force=recorded,
        force_true=rec.force,
        tool_displacement=rec.tool,
        workpiece_displacement=rec.workpiece,
        chip_thickness=rec.chip,
        temperature=rec.temperature,
        once_per_period=run.once,
        period=grid.period_steps * grid.dt,
        tooth_freq=grid.tooth_freq,
        spindle_freq=grid.spindle_freq,
        ramp_time=grid.ramp_time,
        stable=stable,
        sims_ratio=spec_ind.ratio,
        chatter_freq=float("nan") if stable else verdict.chatter_freq,
        force_chatter_freq=float("nan") if stable else spec_ind.chatter_freq,
        growth=grow.growth,
        multiplier=grow.multiplier,
        spectrum_channel=spec_ind.channel,
        spectrum_freq=spec_ind.freq,
        spectrum_amplitude=spec_ind.amplitude,
        peaks=spec_ind.peaks,
        mean_force=rec.force[rec.steady0:].mean(axis=0),
        surface=surface_out,
        dt=grid.dt,
        steps_per_rev=grid.steps_per_rev,
        axial_slices=grid.slices,
        elapsed=time.perf_counter() - t_start,
        diverged_at=run.diverged_at,
        note=note,
    )



@dataclass(frozen=True)
class Segment:
    """A stretch of a run over which the workpiece's and the machine's modes hold.

    Parameters
    ----------
    revolutions : int
        Spindle revolutions of the stretch [-].
    workpiece : ModalSet
        Workpiece modes at the cut point over the stretch.
    enter : callable, optional
        Maps the workpiece's modal state at the end of the previous stretch, an array (n_prev, 2)
        of displacements [m] and velocities [m/s], to this stretch's modes (n, 2). None keeps
        the state as it is (the same modes).
    machine : ModalSet, optional
        Machine (tool-side) modes over the stretch; None: the system's.
    enter_machine : callable, optional
        As ``enter``, for the machine's modal state (e.g. :func:`carry_tool_state`). None keeps
        the state as it is (the same modes).
    """

    revolutions: int
    workpiece: ModalSet
    enter: Callable[[np.ndarray], np.ndarray] | None = None
    machine: ModalSet | None = None
    enter_machine: Callable[[np.ndarray], np.ndarray] | None = None


def carry_tool_state(old: ModalSet, new: ModalSet, z: np.ndarray) -> np.ndarray:
    """The modal state on ``new`` modes that keeps the tool point's displacement and velocity.

    The tool point moves by u = D_old^T q and u' = D_old^T q' (D the modes' directions, one row a
    mode, as the kernel sums them). When the two sets have as many modes, paired by order, the
    new coordinates are the old ones plus the least change (minimum norm) that restores u and u'
    through the new directions, q_new = q + pinv(D_new^T) (u - D_new^T q); otherwise the
    minimum-norm least-squares solution of D_new^T q_new = u. The tool point's motion is kept
    exactly when it lies in the span of the new directions (any three independent ones), else
    to its least-squares projection on them; a mode whose direction did not change keeps its
    coordinate unless a correction is spread over it. The modal energy is not conserved: at the
    same displacement it changes by the change of the modal stiffness.

    Parameters
    ----------
    old, new : ModalSet
        The modes before and after (tool side, tool frame).
    z : ndarray, shape (old.count, 2)
        Displacements [m] and velocities [m/s] of the old modes.

    Returns
    -------
    ndarray, shape (new.count, 2)
    """
    z = np.asarray(z, dtype=float).reshape(old.count, 2)
    d_old = np.asarray(old.direction, dtype=float).reshape(old.count, 3)
    d_new = np.asarray(new.direction, dtype=float).reshape(new.count, 3)
    if new.count == 0:
        return np.zeros((0, 2))
    motion = d_old.T @ z  # (3, 2): displacement and velocity of the tool point
    start = z.copy() if new.count == old.count else np.zeros((new.count, 2))
    correction = np.linalg.lstsq(d_new.T, motion - d_new.T @ start, rcond=None)[0]
    return np.ascontiguousarray(start + correction)


@dataclass(frozen=True)
class SegmentVerdict:
    """The chatter indicators of one stretch of a run.

    Parameters
    ----------
    start_revolution, end_revolution : int
        Revolutions of the run the stretch covers [-].
    start_time, end_time : float
        [s].
    sims_ratio : float
        Ratio criterion on the recorded force of the stretch (after the feed ramp) [-]; NaN when
        fewer than :data:`MIN_SEGMENT_SAMPLES` samples were recorded.
    chatter : bool
        Ratio above 0.10.
    force_chatter_freq : float
        Largest non-forced peak of the stretch's force spectrum [Hz] (NaN without chatter).
    vibration_rms : float
        RMS of the relative tool-workpiece displacement (x, y) about its mean over the stretch [m].
    """

    start_revolution: int
    end_revolution: int
    start_time: float
    end_time: float
    sims_ratio: float
    chatter: bool
    force_chatter_freq: float
    vibration_rms: float


@dataclass(frozen=True)
class SegmentedResult:
    """A run in stretches: the whole run's result and each stretch's indicators."""

    result: SimulationResult
    segments: tuple[SegmentVerdict, ...]


#: fewest output samples of a stretch after the feed ramp for its own ratio criterion
MIN_SEGMENT_SAMPLES = 64


class StretchHeat(Protocol):
    """A heat model advanced stretch by stretch (the finite-element field of a pass)."""

    def state(self, k: int) -> tuple[float, np.ndarray]:
        """Edge temperature [degC] and quasi-static workpiece displacement at the cut point
        (tool frame, shape (3,)) [m] held over stretch ``k``."""

    def advance(self, k: int, energy: float, duration: float) -> None:
        """Take in the cutting energy [J] of stretch ``k``, which lasted ``duration`` [s]."""


def simulate_segments(
    system: MillingSystem,
    spindle_speed: float,
    depth: float,
    segments: list[Segment],
    sample_rate: float = 50_000.0,
    *,
    surface: str = "dexel",
    axial_slices: int | None = None,
    steps_per_tooth: int | None = None,
    ramp_revolutions: float | None = None,
    sensor: SensorModel | None = None,
    thermal: ThermalModel | None = None,
    heat: StretchHeat | None = None,
    progress: Progress | None = None,
) -> SegmentedResult:
    """Simulate a cut whose workpiece modes change from one stretch of revolutions to the next.

    One run (one time grid, one surface memory, one record) whose kernel is advanced stretch by
    stretch: the surface memory (the chip's delay history), the dexel walls, the temperature
    and the force carry over unchanged; the workpiece's modal state is mapped onto the next
    stretch's modes by its ``enter``, and the machine's, when a stretch has its own machine
    modes, by its ``enter_machine`` (unchanged without one). The internal step resolves the
    highest mode of any stretch. With the same modes in every stretch and no ``enter`` the run
    is :func:`simulate_cut`'s to the bit.

    Parameters
    ----------
    system : MillingSystem
        Tool, law, machine modes and the cut; its workpiece modes are ignored (the stretches
        carry theirs), its machine modes hold in the stretches without their own.
    segments : list of Segment
        The stretches, in order; the run lasts the sum of their revolutions.
    spindle_speed, depth, sample_rate, surface, axial_slices, steps_per_tooth, ramp_revolutions, sensor, thermal, progress
        As for :func:`simulate_cut`.
    heat : StretchHeat, optional
        Sets the edge temperature (which K(T) uses) and a quasi-static workpiece displacement
        before each stretch and takes in its cutting energy after it; excludes ``thermal``.

    Returns
    -------
    SegmentedResult
    """
    t_start = time.perf_counter()
    if not segments:
        raise InvalidInputError("segments", [], "at least one stretch")
    for k, seg in enumerate(segments):
        _check(f"segments[{k}].revolutions", seg.revolutions,
               int(seg.revolutions) == seg.revolutions and seg.revolutions >= 1, "an integer >= 1")
    revolutions = int(sum(int(seg.revolutions) for seg in segments))
    if heat is not None and thermal is not None:
        raise InvalidInputError("thermal", thermal, "no lumped heat balance with a stretch-wise heat model")
    _validate(system, spindle_speed, depth, revolutions, sample_rate, surface, axial_slices,
              steps_per_tooth, ramp_revolutions, thermal)
    law = force_law(system, spindle_speed, thermal)
    machines = [system.machine if seg.machine is None else seg.machine for seg in segments]
    parts = [structure(m, seg.workpiece) for m, seg in zip(machines, segments)]
    grid = time_grid(system, spindle_speed, depth, revolutions, sample_rate,
                     max(p.highest_freq for p in parts), steps_per_tooth, axial_slices, ramp_revolutions)
    mem = memory(grid, system, parts[0].modes.count, surface)
    run = None
    bounds = np.concatenate([[0], np.cumsum([int(seg.revolutions) for seg in segments])])
    for k, (seg, part) in enumerate(zip(segments, parts)):
        if k > 0:
            n_machine = machines[k - 1].count
            tool_state = mem.z[:n_machine]
            if seg.enter_machine is not None:
                tool_state = np.asarray(seg.enter_machine(np.ascontiguousarray(tool_state)), dtype=float)
            _check(f"segments[{k}].enter_machine", tool_state.shape, tool_state.shape == (machines[k].count, 2),
                   f"a state of shape ({machines[k].count}, 2)")
            wp_state = mem.z[n_machine:]
            if seg.enter is not None:
                wp_state = np.asarray(seg.enter(np.ascontiguousarray(wp_state)), dtype=float)
            _check(f"segments[{k}].enter", wp_state.shape, wp_state.shape == (seg.workpiece.count, 2),
                   f"a state of shape ({seg.workpiece.count}, 2)")
            mem.z = np.ascontiguousarray(np.concatenate([tool_state, wp_state]))
        S = grid.steps_per_rev
        if heat is not None:
            edge, offset = heat.state(k)
            mem.state[0] = float(edge)
            mem.wp_offset[:] = offset
        e0 = float(mem.energy[0])
        run = run_kernel(grid, law, part, mem, int(bounds[k]) * S, int(bounds[k + 1]) * S, progress)
        if run is not None:
            break
        if heat is not None:
            heat.advance(k, float(mem.energy[0]) - e0, int(seg.revolutions) * S * grid.dt)
    if run is None:
        run = KernelRun(n_fine=int(mem.out_idx[0]), once=mem.once, diverged_at=None)
    result = assemble_result(grid, mem, run, system, depth, sensor, t_start, None)
    verdicts = tuple(_segment_verdict(grid, result, int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]))
    if progress is not None:
        progress(1.0)
    return SegmentedResult(result=result, segments=verdicts)


def _segment_verdict(grid: TimeGrid, result: SimulationResult, rev0: int, rev1: int) -> SegmentVerdict:
    """The ratio criterion and vibration of the record between two revolutions."""
    rev = 2 * np.pi / grid.omega
    t0, t1 = rev0 * rev, rev1 * rev
    fs = grid.sample_rate
    a = max(int(math.ceil(t0 * fs)), int(math.ceil(grid.ramp_time * fs)))
    b = min(int(math.floor(t1 * fs)) + 1, result.force.shape[0])
    ratio, freq, rms = float("nan"), float("nan"), float("nan")
    if b - a >= 2:
        rel = result.tool_displacement[a:b, :2] - result.workpiece_displacement[a:b, :2]
        rms = float(np.sqrt(np.mean(np.sum((rel - rel.mean(axis=0)) ** 2, axis=1))))
    if b - a >= MIN_SEGMENT_SAMPLES:
        forcing = grid.spindle_freq if not grid.uniform else grid.tooth_freq
        ind = spectrum_indicators(result.force[a:b, :2], fs, grid.tooth_freq, forcing)
        ratio, freq = ind.ratio, ind.chatter_freq
    chatter = bool(ratio > 0.10)
    return SegmentVerdict(start_revolution=rev0, end_revolution=rev1, start_time=t0, end_time=t1,
                          sims_ratio=ratio, chatter=chatter,
                          force_chatter_freq=freq if chatter else float("nan"), vibration_rms=rms)


def _first_unbounded(rel: np.ndarray, bound: float) -> int | None:
    """Index of the first row of ``rel`` (n, 3) whose norm is not finite or exceeds ``bound``."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~(np.linalg.norm(rel, axis=1) <= bound)
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def _window_weights(phi: np.ndarray, dtheta: float, entry: float, exit_: float) -> np.ndarray:
    """Share of each bin [phi - dtheta/2, phi + dtheta/2] inside [entry, exit] (angles mod 2 pi)."""
    w = np.zeros_like(phi)
    for shift in (-2 * np.pi, 0.0, 2 * np.pi):
        lo = np.maximum(phi + shift - 0.5 * dtheta, entry)
        hi = np.minimum(phi + shift + 0.5 * dtheta, exit_)
        w += np.clip(hi - lo, 0.0, None) / dtheta
    return np.minimum(w, 1.0)


def _in_window(angle: float, entry: float, exit_: float) -> bool:
    return entry - 1e-9 <= angle <= exit_ + 1e-9


def _walls(ymin, ymax, x0, dx, zc, R, x_range, window_has) -> DexelSurface:
    """Crop the dexel walls to the dexels every slice has seen and express them as deviations."""
    walls = []
    xs = x0 + dx * np.arange(ymin.shape[1])
    cols = (xs >= x_range[0]) & (xs <= x_range[1])
    minus, plus = window_has
    if minus:
        cols &= np.all(np.isfinite(ymin), axis=0)
    if plus:
        cols &= np.all(np.isfinite(ymax), axis=0)
    idx = np.flatnonzero(cols)
    if idx.size == 0 or not (minus or plus):
        return DexelSurface(x=np.zeros(0), z=zc, walls=())
    sl = slice(idx[0], idx[-1] + 1)
    if minus:
        walls.append(SurfaceWall("y_minus", np.ascontiguousarray(ymin[:, sl] + R)))
    if plus:
        walls.append(SurfaceWall("y_plus", np.ascontiguousarray(R - ymax[:, sl])))
    # dexels inside the cropped range that no edge swept (none in practice) inherit a neighbour
    for w in walls:
        d = w.deviation
        bad = ~np.isfinite(d)
        if bad.any():
            for k in range(d.shape[0]):
                good = np.flatnonzero(~bad[k])
                d[k, bad[k]] = np.interp(np.flatnonzero(bad[k]), good, d[k, good])
    x = x0 + dx * np.arange(ymin.shape[1])[sl]
    return DexelSurface(x=x, z=zc, walls=tuple(walls))
