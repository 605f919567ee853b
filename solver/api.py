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
    from .simulate import SensorModel, ThermalModel, simulate_cut

    converted = spec.system_to_si(request.system, request.operation)
    system = assemble_system(converted)
    sensor = None
    if request.sensor is not None:
        s = request.sensor
        sensor = SensorModel(
            resonance=s.resonance_hz, damping_ratio=s.damping_ratio, noise=s.noise_n,
            full_scale=s.full_scale_n, bits=s.bits, seed=s.seed,
        )
    thermal = None
    if request.thermal is not None:
        t = request.thermal
        if t.heat_capacity_j_per_k is not None:
            thermal = ThermalModel(heat_fraction=t.heat_fraction, heat_capacity=t.heat_capacity_j_per_k,
                                   conductance=t.conductance_w_per_k)
        else:  # the request's validation ensures a finite-element workpiece
            duration = request.revolutions * 60.0 / request.spindle_speed_rpm
            thermal = fit_thermal(converted.workpiece_fe, t.heat_fraction, duration)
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
    return spec.simulation_result_from(result, list(request.record))


def solve_diagnosis(campaign, progress: Progress | None = None):
    """Run a diagnosis on a campaign (``millstab.campaign/1``: loaded data, a folder, a zip path or
    zip bytes) and return its report (``millstab.diagnosis/1``)."""
    from .diagnose import diagnose

    return diagnose(campaign, progress)
