"""Wire models of the system spec (``millstab.system/1``) and of the lobe and simulation jobs.

These pydantic models are the single definition of the JSON that every front end takes
(``docs/spec/system.md``, ``cli.md``). Field names carry their unit; :meth:`to_si` converts
once to the SI dataclasses of :mod:`solver.model`. Unknown fields are rejected and every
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
    Discriminator,
    Field,
    Tag,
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


class TBarGeometry(_Model):
    """A T-shaped workpiece (seed paper section 2.4): a vertical bar on a flange clamped at its
    bottom face. Workpiece frame: origin at the centre of the top face of the bar, z up, x along
    the bar depth, y across the bar width."""

    kind: Literal["t_bar"] = "t_bar"
    bar_height_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        description="Height of the vertical bar above the flange [mm]."
    )
    bar_width_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = Field(
        description="Width of the bar, its thin dimension (along y of the workpiece) [mm]."
    )
    bar_depth_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        100.0, description="Depth of the bar and flange (along x of the workpiece) [mm]."
    )
    base_width_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        50.0, description="Width of the flange (along y), at least bar_width_mm [mm]."
    )
    base_thickness_mm: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)] = Field(
        20.0, description="Thickness of the flange [mm]; 0 clamps the root of the bar."
    )
    element_size_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] | None = Field(
        None, description="Target edge length of the quadratic hexahedra [mm]; null: 10 mm."
    )

    @model_validator(mode="after")
    def _base(self) -> "TBarGeometry":
        if self.base_thickness_mm > 0 and self.base_width_mm < self.bar_width_mm:
            raise ValueError(
                f"base_width_mm: got {self.base_width_mm}, expected at least bar_width_mm "
                f"({self.bar_width_mm})"
            )
        return self


class BlockGeometry(_Model):
    """A rectangular block clamped at its bottom face. Workpiece frame: origin at the centre of
    the top face, z up, x along the length, y across the width."""

    kind: Literal["block"]
    length_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        description="Length along x [mm]."
    )
    width_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        description="Width along y [mm]."
    )
    height_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        description="Height along z [mm]; the bottom face is clamped."
    )
    element_size_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] | None = Field(
        None, description="Target edge length of the quadratic hexahedra [mm]; null: 10 mm."
    )


class ClampPlane(_Model):
    """A plane of the mesh frame; the boundary facets lying in it are clamped."""

    axis: Literal["x", "y", "z"] = Field(description="Axis normal to the plane.")
    coordinate_mm: FiniteFloat = Field(description="Coordinate of the plane along the axis [mm].")


class MeshGeometry(_Model):
    """A volume mesh (tetrahedra or hexahedra) read with meshio from a file, clamped at named
    facet sets and/or a plane. Its coordinates are the workpiece frame (z up, the tool axis)."""

    kind: Literal["mesh"]
    path: str = Field(min_length=1, description="Mesh file on the machine that runs the job (any "
                      "volume format meshio reads, e.g. .msh, .vtu, .xdmf, .med).")
    file_unit_mm: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] = Field(
        1.0, description="Length of one coordinate unit of the file [mm] (1: mm, 1000: m)."
    )
    clamped_sets: list[Annotated[str, Field(min_length=1)]] = Field(
        default_factory=list, description="Names of facet sets of the file (meshio cell sets, gmsh "
        "physical groups) held fixed."
    )
    clamped_plane: ClampPlane | None = Field(
        None, description="A plane whose boundary facets are held fixed; null: none."
    )

    @model_validator(mode="after")
    def _clamp(self) -> "MeshGeometry":
        if not self.clamped_sets and self.clamped_plane is None:
            raise ValueError("clamped_sets: expected a clamped face: at least one named facet set, "
                             "or clamped_plane")
        from .dynamics import fe_workpiece as fe
        from .errors import InvalidInputError

        try:  # read the mesh now, so that a file without the clamped face fails the request
            g = mesh_geometry_to_si(self)
            fe.clamped_nodes(g, fe.mesh_and_basis(g)[1])
        except InvalidInputError as exc:
            raise ValueError(str(exc)) from exc
        return self


def mesh_geometry_to_si(g: MeshGeometry):
    """The :class:`~solver.dynamics.fe_workpiece.ImportedMesh` of a mesh geometry."""
    from .dynamics import fe_workpiece as fe

    plane = None if g.clamped_plane is None else (
        "xyz".index(g.clamped_plane.axis), g.clamped_plane.coordinate_mm * 1e-3)
    return fe.ImportedMesh(path=g.path, digest=fe.file_digest(g.path), clamped_sets=tuple(g.clamped_sets),
                           clamped_plane=plane, scale=g.file_unit_mm * 1e-3)


def _geometry_kind(value) -> str:
    """The kind of a workpiece geometry; a geometry without one is a T-bar (the first kind)."""
    if isinstance(value, dict):
        return value.get("kind", "t_bar")
    return getattr(value, "kind", "t_bar")


WorkpieceGeometry = Annotated[
    Union[Annotated[TBarGeometry, Tag("t_bar")], Annotated[BlockGeometry, Tag("block")],
          Annotated[MeshGeometry, Tag("mesh")]],
    Discriminator(_geometry_kind),
]


class WorkpieceMaterial(_Model):
    """Isotropic thermo-elastic material of a finite-element workpiece (Rayleigh damping)."""

    youngs_modulus_gpa: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = Field(
        description="Young's modulus [GPa]."
    )
    poisson_ratio: Annotated[float, Field(gt=-1, lt=0.5, allow_inf_nan=False)] = Field(
        description="Poisson's ratio [-]."
    )
    density_kg_per_m3: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)] = Field(
        description="Mass density [kg/m^3]."
    )
    rayleigh_alpha_per_s: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)] = Field(
        90.0, description="Mass-proportional Rayleigh damping alpha [1/s] (default with beta: about "
        "2 % from 400 Hz to 4 kHz)."
    )
    rayleigh_beta_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        1.5e-6, description="Stiffness-proportional Rayleigh damping beta [s]."
    )
    conductivity_w_per_m_k: Positive = Field(130.0, description="Heat conductivity [W/(m K)].")
    specific_heat_j_per_kg_k: Positive = Field(960.0, description="Specific heat [J/(kg K)].")


class Workpiece(_Model):
    """Workpiece dynamics at the cut point (null workpiece = rigid): modes, a finite-element
    geometry and material reduced to modes at the cut point, or both (all modes act)."""

    modes: list[Mode] = Field(default_factory=list, max_length=5000)
    geometry: WorkpieceGeometry | None = Field(
        None, description="Finite-element geometry (t_bar, block or an imported mesh); null: none.")
    material: WorkpieceMaterial | None = Field(None, description="Material of the geometry.")
    cut_point_mm: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0],
        description="Cut point in the workpiece frame [mm] (default: centre of the top face).",
    )
    cut_radius_mm: Positive | None = Field(
        None, description="Radius of the loaded region around the cut point [mm]; null: the tool radius."
    )
    feed_angle_deg: FiniteFloat = Field(
        0.0, description="Angle from the feed (tool x) to the bar depth (workpiece x), about z [deg]; "
        "0: the feed runs along the bar, 90: across it."
    )
    modes_kept: Annotated[int, Field(ge=1, le=1000)] = Field(
        10, description="Lowest finite-element modes computed (modes without motion at the cut "
        "point are dropped)."
    )

    @model_validator(mode="after")
    def _pair(self) -> "Workpiece":
        if (self.geometry is None) != (self.material is None):
            raise ValueError("workpiece: expected both geometry and material, or neither")
        return self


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
        workpiece=None if system.workpiece is None else workpiece_to_si(system.workpiece, tool.diameter),
        frf=frfs,
        cut=cut,
    )


def workpiece_to_si(wp: Workpiece, tool_diameter: float) -> model.ModalSet:
    """Modes of a workpiece: its listed modes and those of its finite-element model (reduced at
    the cut point by :mod:`solver.dynamics.fe_workpiece`, cached by geometry)."""
    listed = modes_to_si(wp.modes)
    if wp.geometry is None or wp.material is None:
        return listed
    from .dynamics import fe_workpiece as fe

    geometry, material, point, radius, angle = _fe_inputs(wp, tool_diameter)
    fe_modes = fe.workpiece_modes(geometry, material, point, wp.modes_kept, radius, angle)
    return model.ModalSet.concatenate(listed, fe_modes.modes)


def _fe_inputs(wp: Workpiece, tool_diameter: float):
    """SI geometry, material, cut point, cut radius and feed angle of a finite-element workpiece."""
    from .dynamics import fe_workpiece as fe  # scipy.sparse and scikit-fem only when needed

    g, m = wp.geometry, wp.material
    size = None if getattr(g, "element_size_mm", None) is None else g.element_size_mm * 1e-3
    if g.kind == "mesh":
        geometry = mesh_geometry_to_si(g)
    elif g.kind == "block":
        geometry = fe.Block(length=g.length_mm * 1e-3, width=g.width_mm * 1e-3, height=g.height_mm * 1e-3,
                            element_size=size)
    else:
        geometry = fe.TBar(
            bar_height=g.bar_height_mm * 1e-3, bar_width=g.bar_width_mm * 1e-3,
            bar_depth=g.bar_depth_mm * 1e-3, base_width=g.base_width_mm * 1e-3,
            base_thickness=g.base_thickness_mm * 1e-3, element_size=size,
        )
    material = fe.Material(
        youngs_modulus=m.youngs_modulus_gpa * 1e9, poisson_ratio=m.poisson_ratio,
        density=m.density_kg_per_m3, rayleigh_alpha=m.rayleigh_alpha_per_s,
        rayleigh_beta=m.rayleigh_beta_s, conductivity=m.conductivity_w_per_m_k,
        specific_heat=m.specific_heat_j_per_kg_k,
    )
    cut_point = tuple(v * 1e-3 for v in wp.cut_point_mm)
    cut_radius = 0.5 * tool_diameter if wp.cut_radius_mm is None else wp.cut_radius_mm * 1e-3
    return geometry, material, cut_point, cut_radius, math.radians(wp.feed_angle_deg)


def thermal_to_si(request: "SimulationRequest"):
    """The simulation's lumped heat balance (:class:`~solver.simulate.ThermalModel`), or
    None: as given, or, with null capacity and conductance, fitted to the finite-element heat
    conduction of the workpiece over the length of the run."""
    from .simulate import ThermalModel

    t = request.thermal
    if t is None:
        return None
    if t.heat_capacity_j_per_k is not None:
        return ThermalModel(heat_fraction=t.heat_fraction, heat_capacity=t.heat_capacity_j_per_k,
                            conductance=t.conductance_w_per_k)
    from .dynamics import fe_thermal

    geometry, material, point, radius, _ = _fe_inputs(request.system.workpiece, request.system.tool.diameter_mm * 1e-3)
    duration = request.revolutions * 60.0 / request.spindle_speed_rpm
    return fe_thermal.lumped_thermal_model(geometry, material, t.heat_fraction, point, radius, duration=duration)


def modes_to_si(modes: list[Mode]) -> model.ModalSet:
    """Convert a list of wire modes to a :class:`~solver.model.ModalSet`."""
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
    order: Literal[1, 2] = Field(
        1, description="Interpolation order of the state in fdm and krylov (1 or 2; the same map in both)."
    )
    axial_slices: Annotated[int, Field(ge=1, le=200)] | None = Field(
        None, description="Axial slices for a helical cutter; default chosen from the helix."
    )
    spectral_map_depths: Annotated[int, Field(ge=2, le=500)] | None = Field(
        None,
        description="If given, also return the spectral radius on a speed x depth grid with this "
        "many depths (time-domain methods; for charts).",
    )
    harmonics: Annotated[int, Field(ge=0, le=200)] | None = Field(
        None,
        description="multifrequency: highest Fourier order of the directional matrix kept "
        "(0 = zero-order solution); null keeps all.",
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
    heat_capacity_j_per_k: Positive | None = Field(
        None,
        description="Lumped heat capacity of the workpiece [J/K]; null (with a null conductance): "
        "from the heat conduction of the finite-element workpiece."
    )
    conductance_w_per_k: NonNegative | None = Field(
        None,
        description="Heat conductance to the surroundings [W/K]; null: see heat_capacity_j_per_k."
    )

    @model_validator(mode="after")
    def _both(self) -> "ThermalSpec":
        if (self.heat_capacity_j_per_k is None) != (self.conductance_w_per_k is None):
            raise ValueError("thermal: expected both heat_capacity_j_per_k and conductance_w_per_k, or neither")
        return self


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
    ramp_revolutions: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = Field(
        None,
        description="Revolutions over which the feed builds up from zero (soft entry); default a "
        "tenth of the run; 0 starts at full feed.",
    )

    @model_validator(mode="after")
    def _pair(self) -> "SimulationRequest":
        _check_pair(self.system, self.operation)
        if self.thermal is not None and self.thermal.heat_capacity_j_per_k is None and (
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


# ------------------------------------------------------------------------------------- schemas
def schemas() -> dict[str, type[BaseModel]]:
    """Name -> model of every published JSON Schema (``GET /v1/schemas/{name}``, ``docs/schemas/``)."""
    from .atlas.spec import AtlasRequest, AtlasResult, MultibodySpec  # builds on this module
    from .io.models import Campaign  # io.models builds on this module

    return {
        "campaign": Campaign,
        "system": System,
        "operation": Operation,
        "lobe-request": LobeRequest,
        "lobe-result": LobeResult,
        "simulation-request": SimulationRequest,
        "simulation-result": SimulationResult,
        "atlas-request": AtlasRequest,
        "atlas-result": AtlasResult,
        "machine-multibody": MultibodySpec,
    }
