"""Wire models of the stability atlas (``millstab.atlas/1``, ``docs/spec/atlas.md``).

The request is validated here completely, before anything is queued: a pass outside the part,
more radial depth than the wall has left, an empty path or machine positions that do not cover
the path are refused with the field path, the value and what was expected.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from .. import spec
from ..spec import FiniteFloat, NonNegative, NotBool, Positive, _Model

Point2 = Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]
Point3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
Vector3 = Annotated[list[Annotated[float, Field(ge=0, allow_inf_nan=False), NotBool]],
                    Field(min_length=3, max_length=3)]
PositiveVector3 = Annotated[list[Positive], Field(min_length=3, max_length=3)]

#: relative slack of the geometric checks (a pass ending exactly at the part's edge is inside)
_TOL = 1e-9


# ------------------------------------------------------------------------------- workpiece
class WallGeometry(_Model):
    """A thin wall (rib) standing on a base clamped at its bottom face. Workpiece frame: origin at
    the centre of the wall's top face, z up, x along the length, y across the thickness."""

    kind: Literal["wall"] = "wall"
    length_mm: Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False), NotBool] = Field(
        description="Length of the wall along x [mm].")
    height_mm: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False), NotBool] = Field(
        description="Height of the wall above the base along z [mm].")
    thickness_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        description="Thickness of the wall along y before the cut [mm].")
    base_length_mm: NonNegative = Field(0.0, description="Length of the base along x [mm]; at least "
                                        "length_mm when base_thickness_mm > 0.")
    base_width_mm: NonNegative = Field(0.0, description="Width of the base along y [mm]; at least "
                                       "thickness_mm when base_thickness_mm > 0.")
    base_thickness_mm: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False), NotBool] = Field(
        0.0, description="Thickness of the base [mm]; its bottom face is clamped. 0 clamps the wall's "
        "bottom face (u = 0 there).")
    element_size_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] | None = Field(
        None, description="Target edge length of the quadratic hexahedra [mm]; null: 10 mm. The mesh "
        "also follows every pass boundary and station.")

    @model_validator(mode="after")
    def _base(self) -> "WallGeometry":
        if self.base_thickness_mm > 0:
            if self.base_length_mm < self.length_mm:
                raise ValueError(f"base_length_mm: got {self.base_length_mm}, expected at least length_mm "
                                 f"({self.length_mm}) when base_thickness_mm > 0")
            if self.base_width_mm < self.thickness_mm:
                raise ValueError(f"base_width_mm: got {self.base_width_mm}, expected at least thickness_mm "
                                 f"({self.thickness_mm}) when base_thickness_mm > 0")
        return self


class AtlasWorkpiece(_Model):
    """The part before the cut: a finite-element geometry and its material."""

    geometry: WallGeometry
    material: spec.WorkpieceMaterial
    modes_kept: Annotated[int, Field(ge=1, le=1000), NotBool] = Field(
        4, description="Lowest finite-element modes computed per station (modes without motion at "
        "the contact are dropped).")
    contact_length_mm: Positive | None = Field(
        None, description="Length along the path of the loaded face around the tool [mm]; null: "
        "the tool diameter.")


# --------------------------------------------------------------------------------- machine
class MachinePosition(_Model):
    """Tool-point modes measured at one axis position."""

    axes_mm: dict[Literal["x", "y", "z"], FiniteFloat] = Field(
        min_length=1, description="Axis positions of the measurement [mm].")
    modes: list[spec.Mode] = Field(min_length=1, max_length=500)


class BodySpec(_Model):
    """A rigid body of a multi-body machine."""

    name: str = Field(min_length=1, max_length=64)
    mass_kg: Positive
    inertia_kg_m2: PositiveVector3 = Field(description="Principal moments about the centre, along x, y, z.")
    center_mm: Point3 = Field(description="Centre of mass at the home position of the axes [mm].")
    moves_with: list[Literal["x", "y", "z"]] = Field(default_factory=list, description="Axes that carry it.")


class JointSpec(_Model):
    """A linear spring-damper joint between a parent body (null: the fixed base) and a child."""

    name: str = Field(min_length=1, max_length=64)
    parent: str | None
    child: str
    point_mm: Point3 = Field(description="Joint location at the home position [mm].")
    stiffness_n_per_m: PositiveVector3 = Field(description="Translational stiffness along x, y, z.")
    rotational_stiffness_nm_per_rad: PositiveVector3 = Field(description="About x, y, z.")
    damping_ns_per_m: Vector3 = Field(description="Translational viscous damping along x, y, z.")
    rotational_damping_nms_per_rad: Vector3 = Field(description="About x, y, z.")
    moves_with: list[Literal["x", "y", "z"]] = Field(default_factory=list)


class MultibodySpec(_Model):
    """A multi-body machine (seed paper section 3.2): rigid bodies in a tree of joints, moved by
    the machine axes; its tool-point modes are computed at every station's axis positions."""

    bodies: list[BodySpec] = Field(min_length=1, max_length=50)
    joints: list[JointSpec] = Field(min_length=1, max_length=50)
    tool_body: str = Field(description="Body that carries the tool point.")
    tool_point_mm: Point3 = Field(description="Tool point at the home position [mm].")
    max_frequency_hz: Positive = Field(10000.0, description="Highest natural frequency kept [Hz].")

    @model_validator(mode="after")
    def _tree(self) -> "MultibodySpec":
        self.to_model()  # raises InvalidInputError (a ValueError) naming the body or joint
        if self.tool_body not in {b.name for b in self.bodies}:
            raise ValueError(f"tool_body: got {self.tool_body!r}, expected one of the bodies")
        return self

    @classmethod
    def from_model(cls, model, tool_body: str, tool_point, max_frequency_hz: float = 10000.0) -> "MultibodySpec":
        """The wire form of an SI :class:`~solver.dynamics.multibody.MultibodyModel` with its tool
        point [m]."""
        mm = lambda v: [float(x) * 1e3 for x in v]  # noqa: E731
        return cls(
            bodies=[BodySpec(name=b.name, mass_kg=b.mass, inertia_kg_m2=list(b.inertia), center_mm=mm(b.center),
                             moves_with=list(b.moves_with)) for b in model.bodies],
            joints=[JointSpec(name=j.name, parent=j.parent, child=j.child, point_mm=mm(j.point),
                              stiffness_n_per_m=list(j.stiffness[:3]), rotational_stiffness_nm_per_rad=list(j.stiffness[3:]),
                              damping_ns_per_m=list(j.damping[:3]), rotational_damping_nms_per_rad=list(j.damping[3:]),
                              moves_with=list(j.moves_with)) for j in model.joints],
            tool_body=tool_body, tool_point_mm=mm(tool_point), max_frequency_hz=max_frequency_hz,
        )

    def to_model(self):
        """The SI :class:`~solver.dynamics.multibody.MultibodyModel`."""
        from ..dynamics.multibody import Body, Joint, MultibodyModel

        bodies = tuple(Body(b.name, b.mass_kg, tuple(b.inertia_kg_m2), tuple(v * 1e-3 for v in b.center_mm),
                            tuple(b.moves_with)) for b in self.bodies)
        joints = tuple(Joint(j.name, j.parent, j.child, tuple(v * 1e-3 for v in j.point_mm),
                             (*j.stiffness_n_per_m, *j.rotational_stiffness_nm_per_rad),
                             (*j.damping_ns_per_m, *j.rotational_damping_nms_per_rad), tuple(j.moves_with))
                       for j in self.joints)
        return MultibodyModel(bodies, joints)


class AtlasMachine(_Model):
    """Tool-point dynamics along the path: fixed modes, modes measured at several axis positions
    (interpolated between them), or a multi-body model."""

    modes: list[spec.Mode] = Field(default_factory=list, max_length=500,
                                   description="Modes that hold at every position (empty: rigid).")
    positions: list[MachinePosition] | None = Field(
        None, min_length=2, description="Modes measured at axis positions along one axis, the same "
        "number of modes at each, paired by order; between two positions each mode's frequency, "
        "damping ratio, compliance 1/k and direction are interpolated linearly.")
    multibody: MultibodySpec | None = None

    @model_validator(mode="after")
    def _one(self) -> "AtlasMachine":
        given = [n for n in ("positions", "multibody") if getattr(self, n) is not None]
        if len(given) > 1 or (given and self.modes):
            raise ValueError("machine: expected one of modes, positions or multibody")
        if self.positions is not None:
            axes = {tuple(sorted(p.axes_mm)) for p in self.positions}
            if len(axes) != 1 or len(next(iter(axes))) != 1:
                raise ValueError("positions: expected every position on the same single axis "
                                 f"(got axes {sorted(axes)})")
            counts = {len(p.modes) for p in self.positions}
            if len(counts) != 1:
                raise ValueError(f"positions: expected the same number of modes at every position (got {sorted(counts)})")
            (axis,) = next(iter(axes))
            values = [p.axes_mm[axis] for p in self.positions]
            if any(b <= a for a, b in zip(values, values[1:])):
                raise ValueError(f"positions: expected strictly increasing {axis} positions (got {values})")
        return self

    @property
    def axis(self) -> str | None:
        """The axis of ``positions`` (None without positions)."""
        return None if self.positions is None else next(iter(self.positions[0].axes_mm))


class AtlasSystem(_Model):
    tool: spec.Tool
    cutting: spec.Cutting
    machine: AtlasMachine
    workpiece: AtlasWorkpiece


class AtlasOperation(_Model):
    """The cut; the radial depth of each station is its pass's."""

    feed_per_tooth_mm: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False), NotBool]
    milling: Literal["down", "up"]
    workpiece_temperature_degc: Annotated[float, Field(gt=-273.15, le=2000, allow_inf_nan=False), NotBool] = 25.0


# -------------------------------------------------------------------------------- tool path
class Pass(_Model):
    """A straight pass along a wall face."""

    side: Literal["+y", "-y"] = Field(description="Which face of the wall the tool cuts.")
    from_mm: Point2 = Field(description="Tool centre at the start, (x, y) workpiece frame [mm].")
    to_mm: Point2 = Field(description="Tool centre at the end [mm].")
    top_z_mm: FiniteFloat = Field(0.0, description="Top of the engagement [mm].")
    axial_depth_mm: Positive = Field(description="Engaged height from top_z_mm down: the planned depth [mm].")
    radial_depth_mm: Positive = Field(description="Material taken off the face [mm].")


class Toolpath(_Model):
    passes: list[Pass] = Field(min_length=1, max_length=100)
    stations_per_pass: Annotated[int, Field(ge=2, le=200), NotBool] = Field(
        9, description="Stations evenly along each pass, its start and end included.")
    origin_mm: Point3 = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                              description="Workpiece origin in the machine frame [mm].")


class SimulationToolpath(_Model):
    """A time-domain simulation along a pass (the ``toolpath`` of ``millstab.simulate/1``): the
    wall loses material as the tool advances, and its modes at the tool are updated every
    ``update_every_revolutions``; with a ``machine``, so are the machine's, at the tool's axis
    positions."""

    workpiece: AtlasWorkpiece = Field(description="The wall before the cut (its modes follow the path; "
                                      "system.workpiece stays null).")
    passes: list[Pass] = Field(min_length=1, max_length=100, description="The passes, in order: the "
                               "earlier ones are removed before the run, the last one is simulated.")
    update_every_revolutions: Annotated[int, Field(ge=1, le=100000)] = Field(
        10, description="Revolutions between updates of the workpiece's modes and cut point [-].")
    machine: AtlasMachine | None = Field(
        None, description="The machine along the pass, as in the atlas (machine frame): modes measured "
        "at axis positions or a multi-body model, evaluated at the tool's axis positions in every "
        "stretch; its tool-point modes replace system.machine's along the pass. Null: "
        "system.machine's modes hold over the whole pass.")
    origin_mm: Point3 = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                              description="Workpiece origin in the machine frame [mm] (the axis "
                              "positions of toolpath.machine are the tool centre plus this).")

    def simulated(self) -> Pass:
        return self.passes[-1]


class SimulationPathSegment(_Model):
    """One stretch of a simulation along a pass: where the tool is, the wall's state and modes
    there, and the chatter indicators of the stretch's own record."""

    start_revolution: int
    end_revolution: int
    start_time_s: float
    end_time_s: float
    position_mm: list[float] = Field(description="Tool centre at the middle of the stretch, workpiece frame [mm].")
    removal_front_x_mm: float = Field(description="x up to which the simulated pass is removed over the "
                                      "stretch [mm].")
    removed_volume_mm3: float
    wall_thickness_mm: float = Field(description="Thickness the tool leaves at its x [mm].")
    workpiece_modes: list[spec.Mode] = Field(description="The wall's modes at the contact, tool frame, lowest first.")
    machine_modes: list[spec.Mode] | None = Field(
        None, description="With toolpath.machine: the machine's tool-point modes over the stretch, at "
        "the axis positions of position_mm, tool frame, lowest first (those an atlas station there "
        "reports, and those the stretch runs on).")
    sims_ratio: float | None = Field(description="Ratio criterion on the stretch's recorded force (after the "
                                     "feed ramp); null when the stretch has fewer than 64 samples.")
    chatter: bool = Field(description="sims_ratio above 0.10.")
    force_chatter_frequency_hz: float | None = None
    vibration_rms_um: float | None = Field(description="RMS of the relative tool-workpiece displacement "
                                           "(x, y) about its mean over the stretch [um].")
    edge_temperature_degc: float | None = Field(
        None, description="With the finite-element heat field: the mean temperature over the contact that "
        "K(T) uses over the stretch [degC].")
    thermal_displacement_um: list[float] | None = Field(
        None, description="With thermal.expansion: the wall's quasi-static thermal displacement at the "
        "contact over the stretch, tool frame [um].")


#: most segments (updates of the workpiece's modes) of one simulation along a pass
MAX_SEGMENTS = 400


def check_simulation_path(req) -> None:
    """Raise ValueError naming the field when a simulation request's ``toolpath`` does not fit
    its part, its tool, its depths or its length (``req`` a ``spec.SimulationRequest``)."""
    tp = req.toolpath
    g = tp.workpiece.geometry
    p = tp.simulated()
    check_passes(g, tp.passes, req.system.tool.diameter_mm, req.axial_depth_mm)
    last = f"toolpath.passes[{len(tp.passes) - 1}]"
    if req.system.workpiece is not None:
        raise ValueError("system.workpiece: expected null with a toolpath (the wall is toolpath.workpiece)")
    if abs(p.axial_depth_mm - req.axial_depth_mm) > 1e-9 * req.axial_depth_mm:
        raise ValueError(f"{last}.axial_depth_mm: got {p.axial_depth_mm}, expected the simulated axial_depth_mm "
                         f"({req.axial_depth_mm})")
    if abs(p.radial_depth_mm - req.operation.radial_depth_mm) > 1e-9 * p.radial_depth_mm:
        raise ValueError(f"{last}.radial_depth_mm: got {p.radial_depth_mm}, expected operation.radial_depth_mm "
                         f"({req.operation.radial_depth_mm})")
    per_rev = req.system.tool.flutes * req.operation.feed_per_tooth_mm
    length = abs(p.to_mm[0] - p.from_mm[0])
    ramp = 0.1 * req.revolutions if req.ramp_revolutions is None else req.ramp_revolutions
    travel = (req.revolutions - 0.5 * ramp) * per_rev
    if travel > length * (1 + 1e-9):
        most = int(length / per_rev + 0.5 * ramp)
        raise ValueError(f"revolutions: got {req.revolutions}, expected at most about {most}: the tool "
                         f"advances {per_rev:.6g} mm per revolution and the simulated pass is {length:.6g} mm long")
    n_seg = -(-req.revolutions // tp.update_every_revolutions)
    if n_seg > MAX_SEGMENTS:
        raise ValueError(f"toolpath.update_every_revolutions: got {tp.update_every_revolutions}, expected at "
                         f"least {-(-req.revolutions // MAX_SEGMENTS)} (at most {MAX_SEGMENTS} updates per run)")
    if tp.machine is not None:
        if req.system.machine.frf:
            raise ValueError("system.machine.frf: expected none with toolpath.machine (the machine's "
                             "modes along the pass are toolpath.machine's)")
        tol = _TOL * max(g.length_mm, g.height_mm)
        check_machine_covers(tp.machine, [(len(tp.passes) - 1, p)], tp.origin_mm, tol, "toolpath.machine.positions")
    t = req.thermal
    if t is not None and t.expansion:
        if t.heat_capacity_j_per_k is not None:
            raise ValueError("thermal.expansion: got true, expected the finite-element field (null "
                             "heat_capacity_j_per_k and conductance_w_per_k), not a lumped balance")
        if tp.workpiece.material.expansion_coefficient_per_k is None:
            raise ValueError("toolpath.workpiece.material.expansion_coefficient_per_k: got null, expected "
                             "the expansion coefficient [1/K] with thermal.expansion")


class AtlasRequest(_Model):
    """A stability atlas request (``millstab.atlas/1``)."""

    format: Literal["millstab.atlas/1"] = "millstab.atlas/1"
    system: AtlasSystem
    operation: AtlasOperation
    toolpath: Toolpath
    spindle_speed_rpm: spec.SpeedRange
    max_axial_depth_mm: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False), NotBool] = 10.0
    method: Literal["zoa", "multifrequency", "sdm", "fdm", "krylov", "auto"] = "auto"
    discretization: Annotated[int, Field(ge=4, le=1000), NotBool] = 40
    order: Annotated[Literal[1, 2], NotBool] = 1
    axial_slices: Annotated[int, Field(ge=1, le=200), NotBool] | None = None
    harmonics: Annotated[int, Field(ge=0, le=200), NotBool] | None = None
    stations: list[Annotated[int, Field(ge=0), NotBool]] | None = Field(
        None, description="Only these stations (numbered along the whole path from 0); null: all. "
        "The service splits a job this way.")

    @model_validator(mode="after")
    def _path(self) -> "AtlasRequest":
        check_path(self)
        return self

    def station_count(self) -> int:
        return len(self.toolpath.passes) * self.toolpath.stations_per_pass


def check_path(req: AtlasRequest) -> None:
    """Raise ValueError naming the field when the path does not fit the part or the machine."""
    g = req.system.workpiece.geometry
    tol = _TOL * max(g.length_mm, g.height_mm)
    check_passes(g, req.toolpath.passes, req.system.tool.diameter_mm, req.max_axial_depth_mm)
    check_machine_covers(req.system.machine, list(enumerate(req.toolpath.passes)), req.toolpath.origin_mm, tol,
                         "system.machine.positions")
    if req.stations is not None:
        n = req.station_count()
        bad = [s for s in req.stations if s >= n]
        if bad or len(set(req.stations)) != len(req.stations) or not req.stations:
            raise ValueError(f"stations: got {req.stations}, expected distinct station numbers below {n}")


def check_machine_covers(m: AtlasMachine, passes: list[tuple[int, Pass]], origin_mm: list[float], tol: float,
                         field: str) -> None:
    """Raise ValueError naming ``field`` when a machine's measured positions do not cover the
    axis positions (tool centre plus ``origin_mm``) at both ends of every ``(index, pass)``."""
    if m.positions is None:
        return
    axis = m.axis
    k = "xyz".index(axis)
    lo, hi = m.positions[0].axes_mm[axis], m.positions[-1].axes_mm[axis]
    for i, p in passes:
        for pt in (p.from_mm + [p.top_z_mm], p.to_mm + [p.top_z_mm]):
            v = pt[k] + origin_mm[k]
            if v < lo - tol or v > hi + tol:
                raise ValueError(f"{field}: the {axis} positions cover [{lo}, {hi}] mm, expected them to "
                                 f"cover the path (toolpath.passes[{i}] reaches {axis} = {v:.6g} mm)")


def check_passes(g: WallGeometry, passes: list[Pass], tool_diameter_mm: float, max_depth_mm: float) -> None:
    """Raise ValueError naming the field (``toolpath.passes[i]...``) when a pass leaves the wall,
    cuts more than the wall has left, or engages more than ``max_depth_mm``."""
    half_l, half_t = g.length_mm / 2, g.thickness_mm / 2
    tol = _TOL * max(g.length_mm, g.height_mm)
    faces = {"+y": half_t, "-y": -half_t}
    tool_d = tool_diameter_mm
    for i, p in enumerate(passes):
        where = f"toolpath.passes[{i}]"
        for name in ("from_mm", "to_mm"):
            x, y = getattr(p, name)
            if abs(x) > half_l + tol or abs(y) > half_t + tol:
                raise ValueError(f"{where}.{name}: got {getattr(p, name)}, expected a point on the wall's "
                                 f"centre plane within its length (|x| <= {half_l}, |y| <= {half_t} mm)")
        if abs(p.from_mm[1] - p.to_mm[1]) > tol or abs(p.from_mm[0] - p.to_mm[0]) <= tol:
            raise ValueError(f"{where}.to_mm: got {p.to_mm} from {p.from_mm}, expected a pass along the "
                             "wall's length (x changes, y does not)")
        if p.top_z_mm > tol or p.top_z_mm - p.axial_depth_mm < -g.height_mm - tol:
            raise ValueError(f"{where}.axial_depth_mm: got {p.axial_depth_mm} from top_z_mm {p.top_z_mm}, "
                             f"expected an engagement within the wall's height (z from 0 down to -{g.height_mm} mm)")
        if p.axial_depth_mm > max_depth_mm:
            raise ValueError(f"{where}.axial_depth_mm: got {p.axial_depth_mm}, expected at most "
                             f"max_axial_depth_mm ({max_depth_mm})")
        if p.radial_depth_mm > tool_d:
            raise ValueError(f"{where}.radial_depth_mm: got {p.radial_depth_mm}, expected at most the tool "
                             f"diameter ({tool_d})")
        face = faces[p.side]
        left = abs(faces["+y"] - faces["-y"])
        sign = 1 if p.side == "+y" else -1
        new_face = face - sign * p.radial_depth_mm
        if left - p.radial_depth_mm <= tol:
            raise ValueError(f"{where}.radial_depth_mm: got {p.radial_depth_mm}, expected less than the "
                             f"{left:.6g} mm the wall has left on this pass")
        faces[p.side] = new_face


# ---------------------------------------------------------------------------------- results
class AtlasStation(_Model):
    pass_: int = Field(alias="pass")
    index: int = Field(description="Station number within its pass.")
    position_mm: list[float] = Field(description="Tool centre on the path, workpiece frame [mm].")
    removed_volume_mm3: float
    wall_thickness_mm: float | None = Field(description="Thickness left at the station's x over the "
                                            "engaged height [mm].")
    workpiece_modes: list[spec.Mode] = Field(description="In the tool frame (x along the feed, z the "
                                             "tool axis), lowest first.")
    machine_modes: list[spec.Mode] = Field(description="In the tool frame.")
    lobes: spec.LobeResult
    planned_depth_mm: float
    stable_at_planned_depth: list[bool]

    model_config = {**_Model.model_config, "validate_by_name": True, "validate_by_alias": True,
                    "serialize_by_alias": True}


class AtlasPassSummary(_Model):
    pass_: int = Field(alias="pass")
    best_speed_rpm: float
    margin: float = Field(description="Smallest limit along the pass at best_speed_rpm over the planned "
                          "depth (a limit beyond max_axial_depth_mm counts as max_axial_depth_mm).")

    model_config = {**_Model.model_config, "validate_by_name": True, "validate_by_alias": True,
                    "serialize_by_alias": True}


class AtlasResult(_Model):
    """A stability atlas (``millstab.atlas-result/1``)."""

    format: Literal["millstab.atlas-result/1"] = "millstab.atlas-result/1"
    stations: list[AtlasStation]
    passes: list[AtlasPassSummary]
    spindle_speed_rpm: list[float] = Field(description="The speeds of every station's lobes [rpm].")
    max_axial_depth_mm: float
    elapsed_s: float
    provenance: spec.Provenance | None = Field(None, description="Set by the web service.")


def pass_summaries(stations: list[AtlasStation], speeds: np.ndarray, max_depth_mm: float) -> list[AtlasPassSummary]:
    """Per pass, the speed whose smallest limit along the pass, over the planned depth, is largest."""
    out = []
    for p in sorted({s.pass_ for s in stations}):
        mine = [s for s in stations if s.pass_ == p]
        ratio = np.full(speeds.size, np.inf)
        for s in mine:
            lim = np.array([max_depth_mm if b.axial_depth_limit_mm is None else b.axial_depth_limit_mm
                            for b in s.lobes.boundary])
            ratio = np.minimum(ratio, lim / s.planned_depth_mm)
        j = int(np.argmax(ratio))
        out.append(AtlasPassSummary(pass_=p, best_speed_rpm=float(speeds[j]), margin=float(ratio[j])))
    return out
