"""The time-domain simulation along a pass over a wall that loses material as the tool advances.

The run (``millstab.simulate/1`` with a ``toolpath``) is cut into stretches of
``update_every_revolutions``. Over each stretch the wall is the part minus every earlier pass and
minus the simulated pass up to the removal front behind the tool, modelled by element removal on
one structured mesh (:func:`solver.dynamics.fe_workpiece.solve_state`, as the stability atlas
does), and its modes are reduced at the contact around the tool's position at the middle of the
stretch. Between stretches the workpiece's vibration is carried onto the new modes by projecting
its displacement and velocity fields (:func:`~solver.dynamics.fe_workpiece.project_modal_state`);
the surface memory, the dexel walls, the temperature and the machine's vibration carry over
unchanged (:func:`solver.simulate.core.simulate_segments`).

The removal front moves in steps: the mesh conforms to the passes and to fronts every half an
element (:data:`FRONT_SPACING` of the element size) from the pass's start, and a stretch's
front is the last such plane the tool centre has passed at the middle of the stretch. States that share a front share one eigen-solution; only
the reduction at the contact is redone per stretch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..atlas.core import pass_slabs, slab_box, wall_of
from ..dynamics import fe_workpiece as fe
from ..kernels.simulate import feed_position
from ..model import MillingSystem
from ..stability.problem import Progress
from .core import Segment, SegmentedResult, SensorModel, ThermalModel, simulate_segments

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


@dataclass(frozen=True)
class PathSimulation:
    """A simulation along a pass: the run and its stretches."""

    run: SegmentedResult
    stretches: tuple[PathStretch, ...]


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
    progress: Progress | None = None,
) -> PathSimulation:
    """Simulate the last pass of ``toolpath`` (a validated ``SimulationToolpath``) over its wall.

    Parameters
    ----------
    toolpath : solver.atlas.spec.SimulationToolpath
        The wall, the passes and the update interval (wire units).
    system : MillingSystem
        Tool, law, machine modes and the cut (its workpiece is ignored).
    spindle_speed, depth, revolutions, sample_rate, surface, axial_slices, steps_per_tooth, ramp_revolutions, sensor, thermal, progress
        As for :func:`~solver.simulate.simulate_cut`.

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
        stretches.append(PathStretch(
            start_revolution=bounds[k], end_revolution=bounds[k + 1], position_mm=(x, y, p.top_z_mm),
            front_mm=front, removed=removed, wall_thickness_mm=left, basis=basis,
        ))
        if progress is not None:
            progress(0.2 * (k + 1) / len(mids))

    segments = []
    for k, st in enumerate(stretches):
        enter = None
        if k > 0:
            old = stretches[k - 1].basis
            enter = (lambda q, old=old, new=st.basis: fe.project_modal_state(old, new, q))
        segments.append(Segment(revolutions=st.end_revolution - st.start_revolution,
                                workpiece=st.basis.state.modes, enter=enter))
    run = simulate_segments(
        system, spindle_speed, depth, segments, sample_rate, surface=surface, axial_slices=axial_slices,
        steps_per_tooth=steps_per_tooth, ramp_revolutions=ramp_revolutions, sensor=sensor, thermal=thermal,
        progress=None if progress is None else (lambda f: progress(0.2 + 0.8 * f)),
    )
    return PathSimulation(run=run, stretches=tuple(stretches))
