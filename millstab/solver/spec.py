"""Wire models of the system spec (``millstab.system/1``) and of the lobe and simulation jobs.

These pydantic models are the single definition of the JSON that every front end takes
(``../shared/spec/system.md``, ``cli.md``). Field names carry their unit; :meth:`to_si` converts
once to the SI dataclasses of :mod:`millstab.solver.model`. Unknown fields are rejected and every
number is checked against its physical range, so a bad request fails with the field path, the value
and the allowed range.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from . import model

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


# --------------------------------------------------------------------------------------- system
class Tool(_Model):
    """Cutter geometry."""

    diameter_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = Field(
        description="Cutter diameter [mm]."
    )
    flutes: Annotated[int, Field(ge=1, le=32)] = Field(description="Number of flutes.")
    helix_angle_deg: Annotated[float, Field(ge=0, lt=80, allow_inf_nan=False)] = Field(
        0.0, description="Helix angle [deg]."
    )
    pitch_angles_deg: list[Positive] | None = Field(
        None,
        description="Angle from each flute to the next [deg], one per flute, summing to 360; "
        "null for uniform pitch.",
    )
    runout_um: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)] = Field(
        0.0, description="Radial runout of the cutter axis [um]."
    )
    runout_angle_deg: FiniteFloat = Field(
        0.0, description="Angle of the runout offset from flute 1 [deg]."
    )

    @model_validator(mode="after")
    def _pitch(self) -> "Tool":
        p = self.pitch_angles_deg
        if p is not None:
            if len(p) != self.flutes:
                raise ValueError(
                    f"pitch_angles_deg: got {len(p)} angles, expected one per flute ({self.flutes})"
                )
            if abs(sum(p) - 360.0) > 1e-6:
                raise ValueError(f"pitch_angles_deg: got angles summing to {sum(p)}, expected 360")
        return self


class TemperatureLaw(_Model):
    """K(T) = K_std * (c*T)^(-b), T in degC at the cutting edge (seed paper eq. 9)."""

    scale_c_per_degc: Positive = Field(description="Scale c [1/degC].")
    exponent_b: Annotated[float, Field(ge=0, le=5, allow_inf_nan=False)] = Field(
        description="Exponent b [-]."
    )


class ProcessDamping(_Model):
    """Indentation-type process damping: added force C * b * v_normal / V_cut."""

    coefficient_n_per_m: NonNegative = Field(description="Process damping coefficient C [N/m].")


class Cutting(_Model):
    """Linear mechanistic force law per unit axial length (Altintas)."""

    kt_n_per_mm2: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)] = Field(
        description="Tangential cutting coefficient [N/mm^2]."
    )
    kr_n_per_mm2: Annotated[float, Field(ge=0, le=1e5, allow_inf_nan=False)] = Field(
        description="Radial cutting coefficient [N/mm^2]."
    )
    ka_n_per_mm2: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)] = Field(
        0.0, description="Axial cutting coefficient [N/mm^2]."
    )
    kte_n_per_mm: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False)] = Field(
        0.0, description="Tangential edge coefficient [N/mm]."
    )
    kre_n_per_mm: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False)] = Field(
        0.0, description="Radial edge coefficient [N/mm]."
    )
    kae_n_per_mm: Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)] = Field(
        0.0, description="Axial edge coefficient [N/mm]."
    )
    temperature_law: TemperatureLaw | None = Field(
        None, description="Softening of the coefficients with workpiece temperature; null: none."
    )
    process_damping: ProcessDamping | None = Field(
        None, description="Process damping; null: none."
    )


Direction = Union[Literal["x", "y", "z"], Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]]


class Mode(_Model):
    """One modal contribution G(w) = d d^T / (k (1 - (w/wn)^2 + 2 i zeta w/wn))."""

    frequency_hz: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] = Field(
        description="Natural frequency [Hz]."
    )
    damping_ratio: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = Field(
        description="Modal damping ratio [-]."
    )
    stiffness_n_per_m: Annotated[float, Field(gt=0, le=1e13, allow_inf_nan=False)] = Field(
        description="Modal stiffness [N/m]."
    )
    direction: Direction = Field(
        description='"x", "y", "z" or a unit vector [dx, dy, dz] (oblique modes give cross terms).'
    )

    @field_validator("direction")
    @classmethod
    def _unit(cls, v):
        if isinstance(v, list):
            n = math.sqrt(sum(c * c for c in v))
            if abs(n - 1.0) > 1e-3:
                raise ValueError(f"direction: got a vector of length {n:.6g}, expected a unit vector")
        return v

    def direction_vector(self) -> np.ndarray:
        """The mode direction as a unit 3-vector."""
        if isinstance(self.direction, str):
            d = np.zeros(3)
            d["xyz".index(self.direction)] = 1.0
            return d
        d = np.asarray(self.direction, dtype=float)
        return d / np.linalg.norm(d)


class MeasuredFrf(_Model):
    """A measured receptance between two directions at the tool point, given inline."""

    excitation: Literal["x", "y", "z"] = Field(description="Direction of the applied force.")
    response: Literal["x", "y", "z"] = Field(description="Direction of the measured response.")
    frequency_hz: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] = Field(
        min_length=2, description="Frequencies, increasing [Hz]."
    )
    real_m_per_n: list[FiniteFloat] = Field(description="Real part of the receptance [m/N].")
    imag_m_per_n: list[FiniteFloat] = Field(description="Imaginary part of the receptance [m/N].")

    @model_validator(mode="after")
    def _lengths(self) -> "MeasuredFrf":
        n = len(self.frequency_hz)
        if len(self.real_m_per_n) != n or len(self.imag_m_per_n) != n:
            raise ValueError(
                f"real_m_per_n/imag_m_per_n: got lengths {len(self.real_m_per_n)}/"
                f"{len(self.imag_m_per_n)}, expected {n} (one per frequency)"
            )
        if any(b <= a for a, b in zip(self.frequency_hz, self.frequency_hz[1:])):
            raise ValueError("frequency_hz: expected strictly increasing frequencies")
        return self


class Machine(_Model):
    """Tool-point dynamics of the machine: modes and/or a measured receptance."""

    modes: list[Mode] = Field(default_factory=list, max_length=500)
    frf: list[MeasuredFrf] | None = Field(
        None, description="Measured tool-point receptances (xx, yy, and cross terms if measured)."
    )

    @model_validator(mode="after")
    def _some(self) -> "Machine":
        if not self.modes and not self.frf:
            raise ValueError("machine: expected at least one mode or a measured frf")
        return self


class Workpiece(_Model):
    """Workpiece dynamics at the cut point (null workpiece = rigid)."""

    modes: list[Mode] = Field(default_factory=list, max_length=5000)


class System(_Model):
    """A milling system: tool, cutting law, machine and workpiece."""

    tool: Tool
    cutting: Cutting
    machine: Machine
    workpiece: Workpiece | None = None


class Operation(_Model):
    """The cut."""

    radial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = Field(
        description="Radial depth of cut a_e [mm]; equal to the diameter for a slot."
    )
    feed_per_tooth_mm: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = Field(
        description="Feed per tooth f_z [mm]."
    )
    milling: Literal["down", "up"] = Field(description='"down" (climb) or "up" (conventional).')
    workpiece_temperature_degc: Annotated[float, Field(gt=-273.15, le=2000, allow_inf_nan=False)] = Field(
        25.0, description="Workpiece temperature at the cutting edge [degC]."
    )


def _check_pair(system: System, operation: Operation, prefix: str = "") -> None:
    if operation.radial_depth_mm > system.tool.diameter_mm * (1 + 1e-12):
        raise ValueError(
            f"{prefix}operation.radial_depth_mm: got {operation.radial_depth_mm}, expected at most "
            f"the tool diameter ({system.tool.diameter_mm})"
        )
    law = system.cutting.temperature_law
    if law is not None and law.scale_c_per_degc * operation.workpiece_temperature_degc <= 0:
        raise ValueError(
            f"{prefix}operation.workpiece_temperature_degc: got {operation.workpiece_temperature_degc}, "
            "expected > 0 degC when a temperature_law is given (c*T must be positive)"
        )


def system_to_si(system: System, operation: Operation) -> model.MillingSystem:
    """Convert a validated system and operation to the SI model the numerics take."""
    t = system.tool
    if t.pitch_angles_deg is None:
        pitch = np.full(t.flutes, 2 * np.pi / t.flutes)
    else:
        pitch = np.radians(np.asarray(t.pitch_angles_deg, dtype=float))
    tool = model.Tool(
        diameter=t.diameter_mm * 1e-3,
        flutes=t.flutes,
        helix=math.radians(t.helix_angle_deg),
        pitch=pitch,
        runout=t.runout_um * 1e-6,
        runout_angle=math.radians(t.runout_angle_deg),
    )
    c = system.cutting
    law = model.CutLaw(
        K_t=c.kt_n_per_mm2 * 1e6,
        K_r=c.kr_n_per_mm2 * 1e6,
        K_a=c.ka_n_per_mm2 * 1e6,
        K_te=c.kte_n_per_mm * 1e3,
        K_re=c.kre_n_per_mm * 1e3,
        K_ae=c.kae_n_per_mm * 1e3,
        temp_c=None if c.temperature_law is None else c.temperature_law.scale_c_per_degc,
        temp_b=None if c.temperature_law is None else c.temperature_law.exponent_b,
        process_damping=None if c.process_damping is None else c.process_damping.coefficient_n_per_m,
    )
    frfs = tuple(
        model.Frf(
            excitation=f.excitation,
            response=f.response,
            freq=np.asarray(f.frequency_hz, dtype=float),
            receptance=np.asarray(f.real_m_per_n, dtype=float) + 1j * np.asarray(f.imag_m_per_n, dtype=float),
        )
        for f in (system.machine.frf or [])
    )
    cut = model.Cut(
        radial_depth=operation.radial_depth_mm * 1e-3,
        feed_per_tooth=operation.feed_per_tooth_mm * 1e-3,
        down_milling=operation.milling == "down",
        temperature=operation.workpiece_temperature_degc,
    )
    return model.MillingSystem(
        tool=tool,
        law=law,
        machine=modes_to_si(system.machine.modes),
        workpiece=None if system.workpiece is None else modes_to_si(system.workpiece.modes),
        frf=frfs,
        cut=cut,
    )


def modes_to_si(modes: list[Mode]) -> model.ModalSet:
    """Convert a list of wire modes to a :class:`~millstab.solver.model.ModalSet`."""
    return model.ModalSet(
        omega_n=np.array([2 * np.pi * m.frequency_hz for m in modes], dtype=float),
        zeta=np.array([m.damping_ratio for m in modes], dtype=float),
        stiffness=np.array([m.stiffness_n_per_m for m in modes], dtype=float),
        direction=np.array([m.direction_vector() for m in modes], dtype=float).reshape(len(modes), 3),
    )


# ----------------------------------------------------------------------------------------- lobes
METHODS = ("zoa", "multifrequency", "sdm", "fdm", "krylov", "auto")


class SpeedRange(_Model):
    """Spindle speeds spaced evenly from start to stop, both included."""

    start: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False)] = Field(description="[rpm]")
    stop: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False)] = Field(description="[rpm]")
    count: Annotated[int, Field(ge=1, le=20000)] = Field(description="Number of speeds.")

    @model_validator(mode="after")
    def _order(self) -> "SpeedRange":
        if self.count > 1 and self.stop <= self.start:
            raise ValueError(f"stop: got {self.stop}, expected > start ({self.start}) when count > 1")
        return self

    def values(self) -> np.ndarray:
        """The speeds [rpm]."""
        return np.linspace(self.start, self.stop, self.count)


class LobeRequest(_Model):
    """A stability lobe request (``millstab.lobes/1``)."""

    system: System
    operation: Operation
    spindle_speed_rpm: SpeedRange
    max_axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = Field(
        10.0, description="Largest axial depth searched [mm]."
    )
    method: Literal["zoa", "multifrequency", "sdm", "fdm", "krylov", "auto"] = Field(
        "auto", description="Stability method."
    )
    discretization: Annotated[int, Field(ge=4, le=1000)] = Field(
        40, description="Time intervals per tooth period (sdm, fdm, krylov)."
    )
    order: Literal[1, 2] = Field(1, description="Interpolation order of fdm (1 or 2).")
    axial_slices: Annotated[int, Field(ge=1, le=200)] | None = Field(
        None, description="Axial slices for a helical cutter; default chosen from the helix."
    )
    spectral_map_depths: Annotated[int, Field(ge=2, le=500)] | None = Field(
        None,
        description="If given, also return the spectral radius on a speed x depth grid with this "
        "many depths (time-domain methods; for charts).",
    )

    @model_validator(mode="after")
    def _pair(self) -> "LobeRequest":
        _check_pair(self.system, self.operation)
        return self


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
    spectral_radius: list[list[float]] = Field(description="[speed][depth]")


class LobeResult(_Model):
    """A lobe result (``millstab.lobes-result/1``)."""

    format: Literal["millstab.lobes-result/1"] = "millstab.lobes-result/1"
    method: str
    boundary: list[BoundaryPoint]
    lobes: list[LobeCurve] | None = Field(None, description="Lobes per lobe number (zoa).")
    spectral_map: SpectralMap | None = None
    elapsed_s: float


def _opt(v: float, scale: float = 1.0) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v) * scale


def lobe_result_from(lobes: "model.StabilityLobes") -> LobeResult:
    """Wire form of a :class:`~millstab.solver.model.StabilityLobes`."""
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
        method=lobes.method, boundary=pts, lobes=curves, spectral_map=smap, elapsed_s=float(lobes.elapsed)
    )


# ------------------------------------------------------------------------------------ simulation
CHANNELS = (
    "Fx_N", "Fy_N", "Fz_N", "chip_thickness_mm", "x_m", "y_m", "workpiece_x_m", "workpiece_y_m",
    "temperature_degc",
)


class SensorSpec(_Model):
    """A dynamometer model applied to the simulated forces (simulated recordings)."""

    resonance_hz: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] | None = Field(
        None, description="Dynamometer resonance [Hz]; null: ideal sensor."
    )
    damping_ratio: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 0.05
    noise_n: NonNegative = Field(0.0, description="Standard deviation of additive noise [N].")
    full_scale_n: Positive | None = Field(
        None, description="Full scale of the 16-bit converter [N]; null: no quantisation."
    )
    bits: Annotated[int, Field(ge=4, le=32)] = 16
    seed: int = 0


class ThermalSpec(_Model):
    """Heat input of the cut into a lumped workpiece."""

    heat_fraction: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        0.1, description="Fraction of the cutting power that flows into the workpiece [-]."
    )
    heat_capacity_j_per_k: Positive = Field(description="Lumped heat capacity of the workpiece [J/K].")
    conductance_w_per_k: NonNegative = Field(description="Heat conductance to the surroundings [W/K].")


class SimulationRequest(_Model):
    """A time-domain simulation request (``millstab.simulate/1``)."""

    system: System
    operation: Operation
    spindle_speed_rpm: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False)]
    axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]
    revolutions: Annotated[int, Field(ge=1, le=100000)] = 200
    sample_rate_hz: Annotated[float, Field(gt=0, le=1e7, allow_inf_nan=False)] = 50000.0
    surface_model: Literal["dexel", "angular"] = "dexel"
    record: list[Literal[CHANNELS]] = Field(default_factory=lambda: ["Fx_N", "Fy_N"])
    axial_slices: Annotated[int, Field(ge=1, le=200)] | None = None
    steps_per_tooth: Annotated[int, Field(ge=16, le=100000)] | None = Field(
        None, description="Internal integration steps per tooth period; default from the highest mode."
    )
    sensor: SensorSpec | None = None
    thermal: ThermalSpec | None = None

    @model_validator(mode="after")
    def _pair(self) -> "SimulationRequest":
        _check_pair(self.system, self.operation)
        return self


# ------------------------------------------------------------------------------------- schemas
def schemas() -> dict[str, type[BaseModel]]:
    """Name -> model of every published JSON Schema (``GET /v1/schemas/{name}``, ``docs/schemas/``)."""
    return {
        "system": System,
        "operation": Operation,
        "lobe-request": LobeRequest,
        "lobe-result": LobeResult,
        "simulation-request": SimulationRequest,
    }
