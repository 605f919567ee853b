"""The time-domain simulation along a pass over a wall that loses material as the tool advances.

The run (``millstab.simulate/1`` with a ``toolpath``) is cut into stretches of
``update_every_revolutions``. Over each stretch the wall is the part minus every earlier pass and
minus the simulated pass up to the removal front behind the tool, modelled by element removal on
one structured mesh (:func:`solver.dynamics.fe_workpiece.solve_state`, as the stability atlas
does), and its modes are reduced at the contact around the tool's position at the middle of the
stretch. Between stretches the workpiece's vibration is carried onto the new modes by projecting
its displacement and velocity fields (:func:`~solver.dynamics.fe_workpiece.project_modal_state`);
the surface memory, the dexel walls and the temperature carry over unchanged
(:func:`solver.simulate.core.simulate_segments`).

With a ``toolpath.machine`` (the atlas's machine: modes measured at axis positions or a
multi-body model) the machine's tool-point modes of a stretch are those at the axis positions of
the tool's position at its middle (:func:`solver.atlas.core.machine_modes_at`, turned into the
tool frame and without negligible modes, as an atlas station reports them); between stretches
whose machine modes differ, the machine's vibration is carried by keeping the tool point's
displacement and velocity (:func:`~solver.simulate.core.carry_tool_state`). Without one, the
system's machine modes hold over the whole pass and their vibration carries over unchanged.

The removal front moves in steps: the mesh conforms to the passes and to fronts every half an
element (:data:`FRONT_SPACING` of the element size) from the pass's start, and a stretch's
front is the last such plane the tool centre has passed at the middle of the stretch. States that share a front share one eigen-solution; only
the reduction at the contact is redone per stretch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..atlas.core import machine_modes_at, pass_slabs, rotate_modes, significant_modes, slab_box, wall_of
from ..dynamics import fe_thermal as th
from ..dynamics import fe_workpiece as fe
from ..kernels.simulate import feed_position
from ..model import MillingSystem, ModalSet
from ..stability.problem import Progress
from .core import Segment, SegmentedResult, SensorModel, ThermalModel, carry_tool_state, simulate_segments

#: spacing of the removal fronts, as a fraction of the element size [-]
FRONT_SPACING = 0.5


@dataclass(frozen=True)
class PathStretch:
    """One stretch of a simulation along a pass (lengths in mm as on the wire, boxes in m)."""

    start_revolution: int
    end_revolution: int
    position_mm: tuple[float, float, float]
    front_mm: float
    removed: tuple[fe.Box, ...]
    wall_thickness_mm: float
    basis: fe.StateBasis
    contact: fe.Contact
    machine: ModalSet | None = None


def same_modes(a: ModalSet, b: ModalSet) -> bool:
    """Whether two modal sets are equal to the bit."""
    return a.count == b.count and all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in ("omega_n", "zeta", "stiffness", "direction"))


@dataclass(frozen=True)
class PathSimulation:
    """A simulation along a pass: the run, its stretches, and with the finite-element heat
    field the edge temperature [degC] and thermal displacement (tool frame) [m] of each."""

    run: SegmentedResult
    stretches: tuple[PathStretch, ...]
    edge_temperature: tuple[float, ...] | None = None
    thermal_displacement: tuple[np.ndarray, ...] | None = None


@dataclass(frozen=True)
class FieldHeat:
    """The finite-element heat of a pass: a ``heat_fraction`` of the cutting power enters the
    wall over the contact; with an ``expansion_coefficient`` [1/K] its thermal expansion adds to
    the workpiece's displacement."""

    heat_fraction: float
    expansion_coefficient: float | None = None


class PathHeat:
    """The temperature field of the wall under the moving heat input, stretch by stretch.

    Before stretch k the edge temperature is the mean of the field over that stretch's contact
    (the region that carries the force), and the thermal displacement the mean of the
    quasi-static expansion K u = B Theta over it; after the stretch its cutting energy, times the
    heat fraction, enters over its contact as a constant rate while the field advances by backward
    Euler. The coupling is explicit by one stretch: a stretch's heat warms the next ones. When the
    removal front moves, the field is carried to the new state's nodes (the removed material's
    heat leaves with the chips).
    """

    def __init__(self, stretches, solved: dict, wall, material, preheat: float, field: FieldHeat,
                 rotation: float):
        alpha = field.expansion_coefficient
        self._heat = {f: th.state_heat(sv, wall, material, alpha) for f, sv in solved.items()}
        self._stretches = stretches
        self._weights = [fe.contact_weights(solved[st.front_mm], st.contact) for st in stretches]
        self._fraction = float(field.heat_fraction)
        self._preheat = float(preheat)
        self._expansion = alpha is not None
        c, s_ = math.cos(rotation), math.sin(rotation)
        self._to_tool = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        self._front = stretches[0].front_mm
        self._theta = np.zeros(self._heat[self._front].free.size)
        self.edge: list[float] = []
        self.offset: list[np.ndarray] = []

    def _on(self, k: int):
        front = self._stretches[k].front_mm
        if front != self._front:
            self._theta = th.carry_temperature(self._heat[self._front], self._heat[front], self._theta)
            self._front = front
        return self._heat[front]

    def state(self, k: int) -> tuple[float, np.ndarray]:
        heat = self._on(k)
        w = self._weights[k]
        edge = self._preheat + float(w[heat.free] @ self._theta)
        offset = np.zeros(3)
        if self._expansion:
            offset = self._to_tool @ th.expansion_displacement(heat, self._theta, w)
        self.edge.append(edge)
        self.offset.append(offset)
        return edge, offset

    def heat_content(self) -> float:
        """The heat the field holds, integral of rho c Theta over the current state [J]."""
        heat = self._heat[self._front]
        return float(np.sum(heat.C @ self._theta))

    def advance(self, k: int, energy: float, duration: float) -> None:
        heat = self._on(k)
        self._theta = th.advance_temperature(heat, self._theta, self._weights[k],
                                             self._fraction * energy / duration, duration)


def _fronts(mids: list[float], start: float, direction: int, spacing: float) -> list[float]:
    """Removal fronts [mm]: the pass's start and every ``spacing`` from it up to the last of
    ``mids`` (a regular grid: the mesh's elements along the pass keep a few shapes)."""
    reach = max(direction * (x - start) for x in mids)
    return [start + direction * k * spacing for k in range(int(math.floor(reach / spacing + 1e-9)) + 1)]


def simulate_along_path(
    toolpath,
    system: MillingSystem,
    spindle_speed: float,
    depth: float,
    revolutions: int,
    sample_rate: float,
    *,
    surface: str = "dexel",
    axial_slices: int | None = None,
    steps_per_tooth: int | None = None,
    ramp_revolutions: float | None = None,
    sensor: SensorModel | None = None,
    thermal: ThermalModel | None = None,
    field_heat: FieldHeat | None = None,
    progress: Progress | None = None,
) -> PathSimulation:
    """Simulate the last pass of ``toolpath`` (a validated ``SimulationToolpath``) over its wall.

    Parameters
    ----------
    toolpath : solver.atlas.spec.SimulationToolpath
        The wall, the passes, the update interval and optionally the machine along the pass
        (wire units).
    system : MillingSystem
        Tool, law, machine modes and the cut (its workpiece is ignored; its machine modes too
        when ``toolpath.machine`` is given).
    spindle_speed, depth, revolutions, sample_rate, surface, axial_slices, steps_per_tooth, ramp_revolutions, sensor, thermal, progress
        As for :func:`~solver.simulate.simulate_cut`.
    field_heat : FieldHeat, optional
        The finite-element temperature field under the moving heat input (:class:`PathHeat`)
        instead of a lumped ``thermal`` balance.

    Returns
    -------
    PathSimulation
    """
    wp = toolpath.workpiece
    g = wp.geometry
    wall, material = wall_of(wp)
    passes = toolpath.passes
    p = passes[-1]
    slabs = pass_slabs(g, passes)
    direction = 1 if p.to_mm[0] >= p.from_mm[0] else -1
    rotation = 0.0 if direction > 0 else -math.pi
    side_sign = 1 if p.side == "+y" else -1
    z0, z1 = p.top_z_mm - p.axial_depth_mm, p.top_z_mm
    earlier = tuple(slab_box(*slabs[j][:4], q.top_z_mm - q.axial_depth_mm, q.top_z_mm)
                    for j, q in enumerate(passes[:-1]))
    before, after, _, _ = slabs[-1]

    # where the tool centre is at the middle of each stretch
    omega = float(spindle_speed)
    rev = 2 * np.pi / omega
    feed_v = system.cut.feed_per_tooth * system.tool.flutes * omega / (2 * np.pi)
    ramp_revs = 0.1 * revolutions if ramp_revolutions is None else float(ramp_revolutions)
    ramp_t = ramp_revs * rev
    every = int(toolpath.update_every_revolutions)
    bounds = list(range(0, int(revolutions), every)) + [int(revolutions)]
    mids = [p.from_mm[0] + direction * 1e3 * feed_position(0.5 * (a + b) * rev, feed_v, ramp_t)
            for a, b in zip(bounds[:-1], bounds[1:])]
    h_mm = (fe.DEFAULT_ELEMENT_SIZE if wall.element_size is None else wall.element_size) * 1e3
    fronts = _fronts(mids, p.from_mm[0], direction, FRONT_SPACING * h_mm)
    boxes = [slab_box(*slabs[j][:4], q.top_z_mm - q.axial_depth_mm, q.top_z_mm) for j, q in enumerate(passes)]
    boxes += [fe.Box((x * 1e-3, -wall.thickness, -wall.height), (x * 1e-3, wall.thickness, 0.0)) for x in fronts]
    mesh = fe.wall_mesh(wall, tuple(boxes))
    contact_mm = system.tool.diameter * 1e3 if wp.contact_length_mm is None else wp.contact_length_mm

    solved: dict[float, fe.SolvedState] = {}
    stretches = []
    for k, x in enumerate(mids):
        front = max((f for f in fronts if direction * (x - f) >= -1e-9), key=lambda f: direction * f)
        removed = earlier
        if direction * (front - p.from_mm[0]) > 1e-9:
            removed = earlier + (slab_box(before, after, min(p.from_mm[0], front), max(p.from_mm[0], front), z0, z1),)
        if front not in solved:
            solved[front] = fe.solve_state(wall, material, removed, mesh=mesh, modes_kept=wp.modes_kept)
        y = p.from_mm[1]
        contact = fe.Contact(normal_axis=1, normal_sign=side_sign, center=(x * 1e-3, y * 1e-3, p.top_z_mm * 1e-3),
                             radius=0.5 * contact_mm * 1e-3, z_range=(z0 * 1e-3, z1 * 1e-3))
        basis = fe.reduce_state(solved[front], material, contact, rotation)
        left = g.thickness_mm - p.radial_depth_mm
        for j, q in enumerate(passes[:-1]):
            if slabs[j][2] - 1e-9 <= x <= slabs[j][3] + 1e-9:
                left -= q.radial_depth_mm
        machine = None
        if toolpath.machine is not None:
            axes_mm = np.array([x, y, p.top_z_mm]) + np.asarray(toolpath.origin_mm, dtype=float)
            machine = significant_modes(rotate_modes(machine_modes_at(toolpath.machine, axes_mm), rotation))
        stretches.append(PathStretch(
            start_revolution=bounds[k], end_revolution=bounds[k + 1], position_mm=(x, y, p.top_z_mm),
            front_mm=front, removed=removed, wall_thickness_mm=left, basis=basis, contact=contact,
            machine=machine,
        ))
        if progress is not None:
            progress(0.2 * (k + 1) / len(mids))

    segments = []
    for k, st in enumerate(stretches):
        enter, enter_machine = None, None
        if k > 0:
            old = stretches[k - 1].basis
            enter = (lambda q, old=old, new=st.basis: fe.project_modal_state(old, new, q))
            was = stretches[k - 1].machine
            if st.machine is not None and not same_modes(was, st.machine):
                enter_machine = (lambda q, old=was, new=st.machine: carry_tool_state(old, new, q))
        segments.append(Segment(revolutions=st.end_revolution - st.start_revolution,
                                workpiece=st.basis.state.modes, enter=enter, machine=st.machine,
                                enter_machine=enter_machine))
    heat = None
    if field_heat is not None:
        heat = PathHeat(stretches, solved, wall, material, system.cut.temperature, field_heat, rotation)
    run = simulate_segments(
        system, spindle_speed, depth, segments, sample_rate, surface=surface, axial_slices=axial_slices,
        steps_per_tooth=steps_per_tooth, ramp_revolutions=ramp_revolutions, sensor=sensor, thermal=thermal,
        heat=heat, progress=None if progress is None else (lambda f: progress(0.2 + 0.8 * f)),
    )
    if heat is None:
        return PathSimulation(run=run, stretches=tuple(stretches))
    return PathSimulation(run=run, stretches=tuple(stretches), edge_temperature=tuple(heat.edge),
                          thermal_displacement=tuple(heat.offset))
