"""Entry points from wire requests to wire results: one function per job kind.

The CLI, the Celery tasks, the tests and the benchmarks all call these, so a job runs the same
code path wherever it runs.
"""

from __future__ import annotations

import numpy as np

from . import spec
from .dynamics.build import assemble_system, fit_thermal
from .stability import LobeOptions, compute_lobes
from .stability.problem import Progress


def solve_lobes(request: spec.LobeRequest, progress: Progress | None = None) -> spec.LobeResult:
    """Run a lobe request (``millstab.lobes/1``) and return its result (``millstab.lobes-result/1``)."""
    system = assemble_system(spec.system_to_si(request.system, request.operation))
    omega = request.spindle_speed_rpm.values() * 2 * np.pi / 60.0
    options = LobeOptions(
        discretization=request.discretization,
        order=request.order,
        axial_slices=request.axial_slices,
        spectral_map_depths=request.spectral_map_depths,
        harmonics=request.harmonics,
    )
    lobes = compute_lobes(
        system, omega, request.max_axial_depth_mm * 1e-3, request.method, options, progress
    )
    return _speeds_as_requested(spec.lobe_result_from(lobes), request.spindle_speed_rpm.values())


def _speeds_as_requested(result: spec.LobeResult, rpm: np.ndarray) -> spec.LobeResult:
    """The boundary at the speeds as requested: the round trip through rad/s would turn 8000
    into 7999.999999999999."""
    if len(result.boundary) != len(rpm):
        return result
    boundary = [p.model_copy(update={"spindle_speed_rpm": float(n)}) for p, n in zip(result.boundary, rpm)]
    return result.model_copy(update={"boundary": boundary})


def solve_identification(campaign, progress: Progress | None = None):
    """Run an identification on a campaign (``millstab.campaign/1``: loaded data, a folder, a zip
    path or zip bytes) and return its report (``millstab.identification/1``)."""
    from .identify.report import solve_identification as _solve

    return _solve(campaign, progress)


def solve_simulation(
    request: spec.SimulationRequest, progress: Progress | None = None
) -> spec.SimulationResult:
    """Run a simulation request (``millstab.simulate/1``) and return its result
    (``millstab.simulation-result/1``)."""
    from .simulate import SensorModel, simulate_cut

    converted = spec.system_to_si(request.system, request.operation)
    system = assemble_system(converted)
    sensor = None
    if request.sensor is not None:
        s = request.sensor
        sensor = SensorModel(
            resonance=s.resonance_hz, damping_ratio=s.damping_ratio, noise=s.noise_n,
            full_scale=s.full_scale_n, bits=s.bits, seed=s.seed,
        )
    if request.toolpath is not None:
        return _simulate_along_path(request, system, sensor, progress)
    thermal = _lumped_thermal(request, converted)
    result = simulate_cut(
        system,
        request.spindle_speed_rpm * 2 * np.pi / 60.0,
        request.axial_depth_mm * 1e-3,
        revolutions=request.revolutions,
        sample_rate=request.sample_rate_hz,
        surface=request.surface_model,
        axial_slices=request.axial_slices,
        steps_per_tooth=request.steps_per_tooth,
        ramp_revolutions=request.ramp_revolutions,
        sensor=sensor,
        thermal=thermal,
        progress=progress,
    )
    return _cut_as_requested(spec.simulation_result_from(result, list(request.record)), request)


def _cut_as_requested(result: spec.SimulationResult, request: spec.SimulationRequest) -> spec.SimulationResult:
    """The result's speed and depth as requested: the round trip through SI would turn 8000 rpm
    into 7999.999999999999 and 0.9 mm into 0.9000000000000001."""
    return result.model_copy(update={"spindle_speed_rpm": float(request.spindle_speed_rpm),
                                     "axial_depth_mm": float(request.axial_depth_mm)})


def _lumped_thermal(request: spec.SimulationRequest, converted):
    """The lumped heat balance of a request's ``thermal`` (None without one): its own capacity, or
    one fitted to the finite-element workpiece of ``converted`` (the request's validation ensures
    there is one)."""
    from .simulate import ThermalModel

    t = request.thermal
    if t is None:
        return None
    if t.heat_capacity_j_per_k is not None:
        return ThermalModel(heat_fraction=t.heat_fraction, heat_capacity=t.heat_capacity_j_per_k,
                            conductance=t.conductance_w_per_k)
    duration = request.revolutions * 60.0 / request.spindle_speed_rpm
    return fit_thermal(converted.workpiece_fe, t.heat_fraction, duration)


def _simulate_along_path(request, system, sensor, progress) -> spec.SimulationResult:
    """A simulation request with a toolpath: the wall's modes updated as the tool advances, and
    with a thermal spec without a capacity the finite-element heat field under the moving heat."""
    from .atlas.core import wire_modes
    from .atlas.spec import SimulationPathSegment
    from .simulate.path import FieldHeat, simulate_along_path

    t = request.thermal
    thermal, field = None, None
    if t is not None and t.heat_capacity_j_per_k is None:
        field = FieldHeat(heat_fraction=t.heat_fraction, expansion_coefficient=(
            request.toolpath.workpiece.material.expansion_coefficient_per_k if t.expansion else None))
    elif t is not None:
        thermal = _lumped_thermal(request, None)

    sim = simulate_along_path(
        request.toolpath, system, request.spindle_speed_rpm * 2 * np.pi / 60.0, request.axial_depth_mm * 1e-3,
        request.revolutions, request.sample_rate_hz, surface=request.surface_model,
        axial_slices=request.axial_slices, steps_per_tooth=request.steps_per_tooth,
        ramp_revolutions=request.ramp_revolutions, sensor=sensor, thermal=thermal, field_heat=field,
        progress=progress,
    )
    segments = []
    for k, (st, v) in enumerate(zip(sim.stretches, sim.run.segments)):
        edge = None if sim.edge_temperature is None or k >= len(sim.edge_temperature) else sim.edge_temperature[k]
        offset = None
        if field is not None and field.expansion_coefficient is not None and edge is not None:
            offset = [float(c * 1e6) for c in sim.thermal_displacement[k]]
        segments.append(SimulationPathSegment(
            start_revolution=v.start_revolution, end_revolution=v.end_revolution,
            start_time_s=v.start_time, end_time_s=v.end_time, position_mm=list(st.position_mm),
            removal_front_x_mm=st.front_mm, removed_volume_mm3=st.basis.state.removed_volume * 1e9,
            wall_thickness_mm=st.wall_thickness_mm, workpiece_modes=wire_modes(st.basis.state.modes),
            machine_modes=None if st.machine is None else wire_modes(st.machine),
            sims_ratio=None if not np.isfinite(v.sims_ratio) else float(v.sims_ratio), chatter=v.chatter,
            force_chatter_frequency_hz=None if not np.isfinite(v.force_chatter_freq) else float(v.force_chatter_freq),
            vibration_rms_um=None if not np.isfinite(v.vibration_rms) else float(v.vibration_rms * 1e6),
            edge_temperature_degc=None if edge is None else float(edge), thermal_displacement_um=offset,
        ))
    out = _cut_as_requested(spec.simulation_result_from(sim.run.result, list(request.record)), request)
    return out.model_copy(update={"path_segments": segments})


def solve_diagnosis(campaign, progress: Progress | None = None, workers: int = 1, mapper=None):
    """Run a diagnosis on a campaign (``millstab.campaign/1``: loaded data, a folder, a zip path or
    zip bytes) and return its report (``millstab.diagnosis/1``); ``workers`` cut simulations run
    at once (processes, or threads inside a job worker), or ``mapper(tasks) -> features``
    simulates them (:class:`solver.diagnose.simulated.Simulator`)."""
    from .diagnose import diagnose

    return diagnose(campaign, progress, workers=workers, mapper=mapper)
