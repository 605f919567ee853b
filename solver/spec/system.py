"""Wire models of the system spec (``millstab.system/1``): tool, cutting law, machine,
workpiece, and the operation; :func:`system_to_si` converts them to the SI model of
:mod:`solver.model`."""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from .. import model
from ._common import FiniteFloat, NonNegative, NotBool, Positive, _Model


# --------------------------------------------------------------------------------------- system
class Tool(_Model):
    """Cutter geometry."""

    diameter_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        description="Cutter diameter [mm]."
    )
    flutes: Annotated[int, Field(ge=1, le=32), NotBool] = Field(description="Number of flutes.")
    helix_angle_deg: Annotated[float, Field(ge=0, lt=80, allow_inf_nan=False), NotBool] = Field(
        0.0, description="Helix angle [deg]."
    )
    pitch_angles_deg: list[Positive] | None = Field(
        None,
        description="Angle from each flute to the next [deg], one per flute, summing to 360; "
        "null for uniform pitch.",
    )
    runout_um: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False), NotBool] = Field(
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
    exponent_b: Annotated[float, Field(ge=0, le=5, allow_inf_nan=False), NotBool] = Field(
        description="Exponent b [-]."
    )


class ProcessDamping(_Model):
    """Indentation-type process damping: added force C * b * v_normal / V_cut."""

    coefficient_n_per_m: NonNegative = Field(description="Process damping coefficient C [N/m].")


class Cutting(_Model):
    """Linear mechanistic force law per unit axial length (Altintas)."""

    kt_n_per_mm2: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False), NotBool] = Field(
        description="Tangential cutting coefficient [N/mm^2]."
    )
    kr_n_per_mm2: Annotated[float, Field(ge=0, le=1e5, allow_inf_nan=False), NotBool] = Field(
        description="Radial cutting coefficient [N/mm^2]."
    )
    ka_n_per_mm2: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False), NotBool] = Field(
        0.0, description="Axial cutting coefficient [N/mm^2]."
    )
    kte_n_per_mm: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False), NotBool] = Field(
        0.0, description="Tangential edge coefficient [N/mm]."
    )
    kre_n_per_mm: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False), NotBool] = Field(
        0.0, description="Radial edge coefficient [N/mm]."
    )
    kae_n_per_mm: Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False), NotBool] = Field(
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

    frequency_hz: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False), NotBool] = Field(
        description="Natural frequency [Hz]."
    )
    damping_ratio: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False), NotBool] = Field(
        description="Modal damping ratio [-]."
    )
    stiffness_n_per_m: Annotated[float, Field(gt=0, le=1e13, allow_inf_nan=False), NotBool] = Field(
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
    frequency_hz: list[Annotated[float, Field(ge=0, allow_inf_nan=False), NotBool]] = Field(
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
    bar_height_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Height of the vertical bar above the flange [mm]."
    )
    bar_width_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        description="Width of the bar, its thin dimension (along y of the workpiece) [mm]."
    )
    bar_depth_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        100.0, description="Depth of the bar and flange (along x of the workpiece) [mm]."
    )
    base_width_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        50.0, description="Width of the flange (along y), at least bar_width_mm [mm]."
    )
    base_thickness_mm: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        20.0, description="Thickness of the flange [mm]; 0 clamps the root of the bar."
    )
    element_size_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] | None = Field(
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
    length_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Length along x [mm]."
    )
    width_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Width along y [mm]."
    )
    height_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Height along z [mm]; the bottom face is clamped."
    )
    element_size_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] | None = Field(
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
    file_unit_mm: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False), NotBool] = Field(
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
        from ..dynamics import fe_workpiece as fe
        from ..errors import InvalidInputError

        try:  # read the mesh now, so that a file without the clamped face fails the request
            g = mesh_geometry_to_si(self)
            fe.clamped_nodes(g, fe.mesh_and_basis(g)[1])
        except InvalidInputError as exc:
            raise ValueError(str(exc)) from exc
        return self


def mesh_geometry_to_si(g: MeshGeometry):
    """The :class:`~solver.dynamics.fe_workpiece.ImportedMesh` of a mesh geometry."""
    from ..dynamics import fe_workpiece as fe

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

    youngs_modulus_gpa: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Young's modulus [GPa]."
    )
    poisson_ratio: Annotated[float, Field(gt=-1, lt=0.5, allow_inf_nan=False), NotBool] = Field(
        description="Poisson's ratio [-]."
    )
    density_kg_per_m3: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False), NotBool] = Field(
        description="Mass density [kg/m^3]."
    )
    rayleigh_alpha_per_s: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False), NotBool] = Field(
        90.0, description="Mass-proportional Rayleigh damping alpha [1/s] (default with beta: about "
        "2 % from 400 Hz to 4 kHz)."
    )
    rayleigh_beta_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False), NotBool] = Field(
        1.5e-6, description="Stiffness-proportional Rayleigh damping beta [s]."
    )
    conductivity_w_per_m_k: Positive = Field(130.0, description="Heat conductivity [W/(m K)].")
    specific_heat_j_per_kg_k: Positive = Field(960.0, description="Specific heat [J/(kg K)].")
    expansion_coefficient_per_k: Annotated[float, Field(gt=0, le=1e-3, allow_inf_nan=False), NotBool] | None = Field(
        None, description="Linear thermal expansion coefficient alpha [1/K] (eq. 3; aluminium about "
        "2.3e-5); needed by thermal.expansion.")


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
    modes_kept: Annotated[int, Field(ge=1, le=1000), NotBool] = Field(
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

    radial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        description="Radial depth of cut a_e [mm]; equal to the diameter for a slot."
    )
    feed_per_tooth_mm: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False), NotBool] = Field(
        description="Feed per tooth f_z [mm]."
    )
    milling: Literal["down", "up"] = Field(description='"down" (climb) or "up" (conventional).')
    workpiece_temperature_degc: Annotated[float, Field(gt=-273.15, le=2000, allow_inf_nan=False), NotBool] = Field(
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


def operation_to_si(operation: Operation) -> model.Cut:
    """The cut of ``operation`` in SI (unit conversion only)."""
    return model.Cut(
        radial_depth=operation.radial_depth_mm * 1e-3,
        feed_per_tooth=operation.feed_per_tooth_mm * 1e-3,
        down_milling=operation.milling == "down",
        temperature=operation.workpiece_temperature_degc,
    )


def system_to_si(system: System, operation: Operation) -> model.MillingSystem:
    """Convert a validated system and operation to SI (unit conversion only).

    A finite-element workpiece comes back as its SI description (``workpiece_fe``), not
    reduced: :func:`solver.dynamics.build.assemble_system` turns the result into the system the
    numerics take.
    """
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
    cut = operation_to_si(operation)
    wp = system.workpiece
    return model.MillingSystem(
        tool=tool,
        law=law,
        machine=modes_to_si(system.machine.modes),
        workpiece=None if wp is None else modes_to_si(wp.modes),
        frf=frfs,
        cut=cut,
        workpiece_fe=None if wp is None else fe_workpiece_to_si(wp, tool.diameter),
    )


def fe_workpiece_to_si(wp: Workpiece, tool_diameter: float) -> model.FeWorkpiece | None:
    """The SI description of a workpiece's finite-element model (geometry, material, cut
    point, cut radius, feed angle), or None without one; ``tool_diameter`` [m] is the default
    cut radius's diameter. Nothing is meshed or solved here
    (:func:`solver.dynamics.build.assemble_system` does)."""
    if wp.geometry is None or wp.material is None:
        return None
    from ..dynamics import fe_workpiece as fe  # scipy.sparse only when needed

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
    return model.FeWorkpiece(
        geometry=geometry, material=material, cut_point=tuple(v * 1e-3 for v in wp.cut_point_mm),
        cut_radius=0.5 * tool_diameter if wp.cut_radius_mm is None else wp.cut_radius_mm * 1e-3,
        rotation=math.radians(wp.feed_angle_deg), modes_kept=wp.modes_kept,
    )


def modes_to_si(modes: list[Mode]) -> model.ModalSet:
    """Convert a list of wire modes to a :class:`~solver.model.ModalSet`."""
    return model.ModalSet(
        omega_n=np.array([2 * np.pi * m.frequency_hz for m in modes], dtype=float),
        zeta=np.array([m.damping_ratio for m in modes], dtype=float),
        stiffness=np.array([m.stiffness_n_per_m for m in modes], dtype=float),
        direction=np.array([m.direction_vector() for m in modes], dtype=float).reshape(len(modes), 3),
    )
