"""Wire models of the job requests: lobes (``millstab.lobes/1``) and simulation
(``millstab.simulate/1``)."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, StrictBool, model_validator

from ._common import Int, NonNegative, NotBool, Positive, _Model
from .system import Operation, System, _check_pair


# ----------------------------------------------------------------------------------------- lobes
METHODS = ("zoa", "multifrequency", "sdm", "fdm", "krylov", "auto")


class SpeedRange(_Model):
    """Spindle speeds spaced evenly from start to stop, both included."""

    start: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False), NotBool] = Field(description="[rpm]")
    stop: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False), NotBool] = Field(description="[rpm]")
    count: Annotated[int, Field(ge=1, le=20000), NotBool] = Field(description="Number of speeds.")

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
    max_axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        10.0, description="Largest axial depth searched [mm]."
    )
    method: Literal["zoa", "multifrequency", "sdm", "fdm", "krylov", "auto"] = Field(
        "auto", description="Stability method."
    )
    discretization: Annotated[int, Field(ge=4, le=1000), NotBool] = Field(
        40, description="Time intervals per tooth period (sdm, fdm, krylov)."
    )
    order: Annotated[Literal[1, 2], NotBool] = Field(
        1, description="Interpolation order of the state in fdm and krylov (1 or 2; the same map in both)."
    )
    axial_slices: Annotated[int, Field(ge=1, le=200), NotBool] | None = Field(
        None, description="Axial slices for a helical cutter; default chosen from the helix."
    )
    spectral_map_depths: Annotated[int, Field(ge=2, le=500), NotBool] | None = Field(
        None,
        description="If given, also return the spectral radius on a speed x depth grid with this "
        "many depths (time-domain methods; for charts).",
    )
    harmonics: Annotated[int, Field(ge=0, le=200), NotBool] | None = Field(
        None,
        description="multifrequency: highest Fourier order of the directional matrix kept "
        "(0 = zero-order solution); null keeps all.",
    )

    @model_validator(mode="after")
    def _pair(self) -> "LobeRequest":
        _check_pair(self.system, self.operation)
        return self


# ------------------------------------------------------------------------------------ simulation
CHANNELS = (
    "Fx_N", "Fy_N", "Fz_N", "chip_thickness_mm", "x_m", "y_m", "workpiece_x_m", "workpiece_y_m",
    "temperature_degc",
)


class SensorSpec(_Model):
    """A dynamometer model applied to the simulated forces (simulated recordings)."""

    resonance_hz: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False), NotBool] | None = Field(
        None, description="Dynamometer resonance [Hz]; null: ideal sensor."
    )
    damping_ratio: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False), NotBool] = 0.05
    noise_n: NonNegative = Field(0.0, description="Standard deviation of additive noise [N].")
    full_scale_n: Positive | None = Field(
        None, description="Full scale of the 16-bit converter [N]; null: no quantisation."
    )
    bits: Annotated[int, Field(ge=4, le=32), NotBool] = 16
    seed: Int = 0


class ThermalSpec(_Model):
    """Heat input of the cut into a lumped workpiece."""

    heat_fraction: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False), NotBool] = Field(
        0.1, description="Fraction of the cutting power that flows into the workpiece [-]."
    )
    heat_capacity_j_per_k: Positive | None = Field(
        None,
        description="Lumped heat capacity of the workpiece [J/K]; null (with a null conductance): "
        "from the heat conduction of the finite-element workpiece."
    )
    conductance_w_per_k: NonNegative | None = Field(
        None,
        description="Heat conductance to the surroundings [W/K]; null: see heat_capacity_j_per_k."
    )
    expansion: StrictBool = Field(
        False, description="Along a pass with the finite-element field (null capacity): the wall's "
        "thermal expansion adds to the workpiece displacement at the tool.")

    @model_validator(mode="after")
    def _both(self) -> "ThermalSpec":
        if (self.heat_capacity_j_per_k is None) != (self.conductance_w_per_k is None):
            raise ValueError("thermal: expected both heat_capacity_j_per_k and conductance_w_per_k, or neither")
        return self


class SimulationRequest(_Model):
    """A time-domain simulation request (``millstab.simulate/1``)."""

    system: System
    operation: Operation
    spindle_speed_rpm: Annotated[float, Field(gt=0, le=500000, allow_inf_nan=False), NotBool]
    axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool]
    revolutions: Annotated[int, Field(ge=1, le=100000), NotBool] = 200
    sample_rate_hz: Annotated[float, Field(gt=0, le=1e7, allow_inf_nan=False), NotBool] = 50000.0
    surface_model: Literal["dexel", "angular"] = "dexel"
    record: list[Literal[CHANNELS]] = Field(default_factory=lambda: ["Fx_N", "Fy_N"])
    axial_slices: Annotated[int, Field(ge=1, le=200), NotBool] | None = None
    steps_per_tooth: Annotated[int, Field(ge=16, le=100000), NotBool] | None = Field(
        None, description="Internal integration steps per tooth period; default from the highest mode."
    )
    sensor: SensorSpec | None = None
    thermal: ThermalSpec | None = None
    ramp_revolutions: Annotated[float, Field(ge=0, allow_inf_nan=False), NotBool] | None = Field(
        None,
        description="Revolutions over which the feed builds up from zero (soft entry); default a "
        "tenth of the run; 0 starts at full feed.",
    )
    # the tool path's models (solver.atlas.spec) build on this package: the annotation is resolved
    # when solver.spec has imported them (its __init__)
    toolpath: "SimulationToolpath | None" = Field(
        None, description="Simulate along the last of these passes over a wall that loses material as "
        "the tool advances (docs/simulate.md); null: a fixed workpiece.")

    @model_validator(mode="after")
    def _pair(self) -> "SimulationRequest":
        _check_pair(self.system, self.operation)
        if self.toolpath is not None:
            from ..atlas.spec import check_simulation_path

            check_simulation_path(self)
        elif self.thermal is not None and self.thermal.expansion:
            raise ValueError("thermal.expansion: got true, expected false without a toolpath (the expansion "
                             "follows the finite-element field of a pass)")
        if self.thermal is not None and self.thermal.heat_capacity_j_per_k is None and self.toolpath is None and (
            self.system.workpiece is None or self.system.workpiece.geometry is None
        ):
            raise ValueError(
                "thermal.heat_capacity_j_per_k: got null, expected a value unless the workpiece has "
                "a finite-element geometry"
            )
        if self.ramp_revolutions is not None and self.ramp_revolutions >= self.revolutions:
            raise ValueError(
                f"ramp_revolutions: got {self.ramp_revolutions}, expected less than revolutions "
                f"({self.revolutions})"
            )
        return self
