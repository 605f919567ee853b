"""The stability atlas: lobes at every station of a tool path.

At each station the part is the wall minus everything cut before it (the earlier passes, and the
current pass from its start up to the station), modelled by element removal on one structured
mesh that conforms to every pass boundary and station (:func:`~solver.dynamics.fe_workpiece.
in_process_modes`); its modes are reduced at the contact region around the tool, on the face the
pass cuts. The machine's tool-point modes are those of the station's axis positions. The lobes
come from the registry of :mod:`solver.stability` through :func:`solver.api.solve_lobes`, on
exactly the modes the station reports, so a lobe request built from a station's modes gives the
station's lobes.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from .. import spec
from ..api import solve_lobes
from ..dynamics import fe_workpiece as fe
from ..model import ModalSet
from ..stability.problem import Progress
from .spec import AtlasRequest, AtlasResult, AtlasStation, pass_summaries

log = logging.getLogger(__name__)

#: a mode whose static compliance at the contact is below this fraction of the largest of its
#: set is left out: it adds nothing to the receptance there and would carry a near-infinite
#: modal stiffness
MIN_COMPLIANCE_FRACTION = 1e-4


@dataclass(frozen=True)
class Station:
    """One station of the path (lengths in mm, as on the wire; ``removed`` in m)."""

    number: int
    pass_index: int
    index: int
    position_mm: tuple[float, float, float]
    removed: tuple[fe.Box, ...]
    wall_thickness_mm: float
    rotation: float
    side_sign: int
    z_range_mm: tuple[float, float]
    radial_depth_mm: float
    planned_depth_mm: float


def _pass_boxes(req: AtlasRequest) -> list[tuple[float, float, float, float]]:
    """Per pass: the y of the face before and after it [mm], and its x range [mm]."""
    return pass_slabs(req.system.workpiece.geometry, req.toolpath.passes)


def pass_slabs(g, passes) -> list[tuple[float, float, float, float]]:
    """Per pass of a wall geometry: the y of the face before and after it [mm], and its x range [mm]."""
    faces = {"+y": g.thickness_mm / 2, "-y": -g.thickness_mm / 2}
    out = []
    for p in passes:
        sign = 1 if p.side == "+y" else -1
        before = faces[p.side]
        after = before - sign * p.radial_depth_mm
        faces[p.side] = after
        out.append((before, after, min(p.from_mm[0], p.to_mm[0]), max(p.from_mm[0], p.to_mm[0])))
    return out


def slab_box(before: float, after: float, x0: float, x1: float, z0: float, z1: float) -> fe.Box:
    """The SI box between two face positions (y), over an x and a z range [mm]."""
    lo, hi = min(before, after), max(before, after)
    return fe.Box((x0 * 1e-3, lo * 1e-3, z0 * 1e-3), (x1 * 1e-3, hi * 1e-3, z1 * 1e-3))


def stations(req: AtlasRequest) -> list[Station]:
    """Every station of the path, in order, with the material removed before it."""
    g = req.system.workpiece.geometry
    slabs = _pass_boxes(req)
    n = req.toolpath.stations_per_pass
    out = []
    for i, p in enumerate(req.toolpath.passes):
        z0, z1 = p.top_z_mm - p.axial_depth_mm, p.top_z_mm
        earlier = [slab_box(*slabs[j][:4], req.toolpath.passes[j].top_z_mm - req.toolpath.passes[j].axial_depth_mm,
                        req.toolpath.passes[j].top_z_mm) for j in range(i)]
        before, after, _, _ = slabs[i]
        dx = p.to_mm[0] - p.from_mm[0]
        for s in range(n):
            f = s / (n - 1)
            x = p.from_mm[0] + f * dx
            y = p.from_mm[1] + f * (p.to_mm[1] - p.from_mm[1])
            removed = list(earlier)
            if s > 0:
                removed.append(slab_box(before, after, min(p.from_mm[0], x), max(p.from_mm[0], x), z0, z1))
            # the thickness the tool leaves at x (before the tool at the pass's first station)
            left = g.thickness_mm
            for j in range(i):
                if slabs[j][2] - 1e-9 <= x <= slabs[j][3] + 1e-9:
                    left -= req.toolpath.passes[j].radial_depth_mm
            if s > 0:
                left -= p.radial_depth_mm
            out.append(Station(
                number=i * n + s, pass_index=i, index=s, position_mm=(x, y, p.top_z_mm),
                removed=tuple(removed), wall_thickness_mm=left,
                rotation=-math.atan2(0.0, dx), side_sign=1 if p.side == "+y" else -1,
                z_range_mm=(z0, z1), radial_depth_mm=p.radial_depth_mm, planned_depth_mm=p.axial_depth_mm,
            ))
    return out


def wall_and_material(req: AtlasRequest) -> tuple[fe.Wall, fe.Material]:
    """SI geometry and material of the request's workpiece."""
    return wall_of(req.system.workpiece)


def wall_of(workpiece) -> tuple[fe.Wall, fe.Material]:
    """SI geometry and material of a wire wall workpiece (``AtlasWorkpiece``)."""
    g, m = workpiece.geometry, workpiece.material
    wall = fe.Wall(
        length=g.length_mm * 1e-3, height=g.height_mm * 1e-3, thickness=g.thickness_mm * 1e-3,
        base_length=g.base_length_mm * 1e-3, base_width=g.base_width_mm * 1e-3,
        base_thickness=g.base_thickness_mm * 1e-3,
        element_size=None if g.element_size_mm is None else g.element_size_mm * 1e-3,
    )
    material = fe.Material(
        youngs_modulus=m.youngs_modulus_gpa * 1e9, poisson_ratio=m.poisson_ratio,
        density=m.density_kg_per_m3, rayleigh_alpha=m.rayleigh_alpha_per_s,
        rayleigh_beta=m.rayleigh_beta_s, conductivity=m.conductivity_w_per_m_k,
        specific_heat=m.specific_heat_j_per_kg_k,
    )
    return wall, material


def path_mesh(req: AtlasRequest, all_stations: list[Station]):
    """The wall's mesh, conforming to every pass's material and every station's x."""
    wall, _ = wall_and_material(req)
    slabs = _pass_boxes(req)
    boxes = [slab_box(*slabs[j][:4], p.top_z_mm - p.axial_depth_mm, p.top_z_mm) for j, p in enumerate(req.toolpath.passes)]
    boxes += [fe.Box((s.position_mm[0] * 1e-3, -wall.thickness, -wall.height), (s.position_mm[0] * 1e-3, wall.thickness, 0.0))
              for s in all_stations]
    return fe.wall_mesh(wall, tuple(boxes))


def rotate_modes(modes: ModalSet, rotation: float) -> ModalSet:
    """A modal set with its directions turned about z by ``rotation`` [rad] (machine frame to
    the tool frame of a pass, whose feed is along x)."""
    c, s = math.cos(rotation), math.sin(rotation)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return ModalSet(omega_n=modes.omega_n, zeta=modes.zeta, stiffness=modes.stiffness,
                    direction=np.ascontiguousarray(modes.direction @ R.T))


def significant_modes(modes: ModalSet) -> ModalSet:
    """The modes of a set whose compliance is not negligible (:data:`MIN_COMPLIANCE_FRACTION`),
    lowest first (stable order among equal frequencies): the modes :func:`wire_modes` reports."""
    if modes.count == 0:
        return modes
    comp = 1.0 / modes.stiffness
    keep = np.flatnonzero(comp >= MIN_COMPLIANCE_FRACTION * comp.max())
    keep = keep[np.argsort(modes.omega_n[keep], kind="stable")]
    if np.array_equal(keep, np.arange(modes.count)):
        return modes
    return ModalSet(omega_n=modes.omega_n[keep], zeta=modes.zeta[keep], stiffness=modes.stiffness[keep],
                    direction=np.ascontiguousarray(modes.direction[keep]))


def wire_modes(modes: ModalSet) -> list[spec.Mode]:
    """Wire modes of a modal set, lowest first, without those of negligible compliance."""
    modes = significant_modes(modes)
    out = []
    for j in range(modes.count):
        d = modes.direction[j] / np.linalg.norm(modes.direction[j])
        out.append(spec.Mode(frequency_hz=float(modes.omega_n[j] / (2 * np.pi)), damping_ratio=float(modes.zeta[j]),
                             stiffness_n_per_m=float(modes.stiffness[j]), direction=[float(v) for v in d]))
    return out


def machine_modes(req: AtlasRequest, station: Station) -> ModalSet:
    """Tool-point modes of the machine at the station's axis positions, machine frame."""
    axes_mm = np.asarray(station.position_mm) + np.asarray(req.toolpath.origin_mm)
    return machine_modes_at(req.system.machine, axes_mm)


def machine_modes_at(m, axes_mm) -> ModalSet:
    """Tool-point modes of a machine (an ``AtlasMachine``: fixed modes, measured positions or a
    multi-body model) at axis positions ``axes_mm`` (x, y, z) [mm], machine frame."""
    axes_mm = np.asarray(axes_mm, dtype=float)
    if m.multibody is not None:
        model = m.multibody.to_model()
        positions = {a: float(axes_mm[k]) * 1e-3 for k, a in enumerate("xyz")}
        return model.modes(m.multibody.tool_body, tuple(v * 1e-3 for v in m.multibody.tool_point_mm), positions,
                           f_max=m.multibody.max_frequency_hz)
    if m.positions is None:
        return spec.modes_to_si(m.modes)
    return interpolate_positions(m, float(axes_mm["xyz".index(m.axis)]))


def interpolate_positions(machine, value_mm: float) -> ModalSet:
    """Modes between two measured positions: frequency, damping ratio, compliance and direction
    of each mode (paired by order) linear in the axis position; constant beyond the ends."""
    axis = machine.axis
    xs = np.array([p.axes_mm[axis] for p in machine.positions])
    sets = [spec.modes_to_si(p.modes) for p in machine.positions]
    j = int(np.clip(np.searchsorted(xs, value_mm) - 1, 0, xs.size - 2))
    w = float(np.clip((value_mm - xs[j]) / (xs[j + 1] - xs[j]), 0.0, 1.0))
    a, b = sets[j], sets[j + 1]
    da, db = a.direction.copy(), b.direction.copy()
    flip = np.einsum("ij,ij->i", da, db) < 0  # a direction and its opposite are the same mode
    db[flip] *= -1
    d = (1 - w) * da + w * db
    d /= np.linalg.norm(d, axis=1)[:, None]
    comp = (1 - w) / a.stiffness + w / b.stiffness
    return ModalSet(omega_n=(1 - w) * a.omega_n + w * b.omega_n, zeta=(1 - w) * a.zeta + w * b.zeta,
                    stiffness=1.0 / comp, direction=np.ascontiguousarray(d))


def station_lobe_request(req: AtlasRequest, station: Station, machine: list[spec.Mode],
                         workpiece: list[spec.Mode]) -> spec.LobeRequest:
    """The lobe request (``millstab.lobes/1``) of a station: machine plus workpiece modes."""
    s = req.system
    return spec.LobeRequest(
        system=spec.System(tool=s.tool, cutting=s.cutting, machine=spec.Machine(modes=machine + workpiece)),
        operation=spec.Operation(radial_depth_mm=station.radial_depth_mm,
                                 feed_per_tooth_mm=req.operation.feed_per_tooth_mm,
                                 milling=req.operation.milling,
                                 workpiece_temperature_degc=req.operation.workpiece_temperature_degc),
        spindle_speed_rpm=req.spindle_speed_rpm, max_axial_depth_mm=req.max_axial_depth_mm, method=req.method,
        discretization=req.discretization, order=req.order, axial_slices=req.axial_slices, harmonics=req.harmonics,
    )


def solve_atlas(req: AtlasRequest, progress: Progress | None = None) -> AtlasResult:
    """Run an atlas request (``millstab.atlas/1``) and return its result (``millstab.atlas-result/1``)."""
    t0 = time.perf_counter()
    everything = stations(req)
    chosen = everything if req.stations is None else [everything[k] for k in sorted(req.stations)]
    wall, material = wall_and_material(req)
    mesh = path_mesh(req, everything)
    wp = req.system.workpiece
    contact_mm = req.system.tool.diameter_mm if wp.contact_length_mm is None else wp.contact_length_mm
    speeds = req.spindle_speed_rpm.values()
    out = []
    for k, st in enumerate(chosen):
        contact = fe.Contact(
            normal_axis=1, normal_sign=st.side_sign, center=tuple(v * 1e-3 for v in st.position_mm),
            radius=0.5 * contact_mm * 1e-3, z_range=(st.z_range_mm[0] * 1e-3, st.z_range_mm[1] * 1e-3),
        )
        state = fe.in_process_modes(wall, material, st.removed, contact, mesh=mesh, modes_kept=wp.modes_kept,
                                    rotation=st.rotation)
        wmodes = wire_modes(state.modes)
        mmodes = wire_modes(rotate_modes(machine_modes(req, st), st.rotation))
        lobes = solve_lobes(station_lobe_request(req, st, mmodes, wmodes))
        limit = np.array([np.inf if b.axial_depth_limit_mm is None else b.axial_depth_limit_mm for b in lobes.boundary])
        out.append(AtlasStation(
            pass_=st.pass_index, index=st.index, position_mm=list(st.position_mm),
            removed_volume_mm3=state.removed_volume * 1e9, wall_thickness_mm=st.wall_thickness_mm,
            workpiece_modes=wmodes, machine_modes=mmodes, lobes=lobes, planned_depth_mm=st.planned_depth_mm,
            stable_at_planned_depth=[bool(st.planned_depth_mm < v) for v in limit],
        ))
        log.info("atlas station done", extra={"station": st.number, "pass": st.pass_index,
                                               "first_hz": float(state.all_freq[0]), "dofs": state.dofs})
        if progress is not None:
            progress((k + 1) / len(chosen))
    return AtlasResult(
        stations=out, passes=pass_summaries(out, speeds, req.max_axial_depth_mm),
        spindle_speed_rpm=[float(v) for v in speeds], max_axial_depth_mm=req.max_axial_depth_mm,
        elapsed_s=time.perf_counter() - t0,
    )
