"""Entry points from wire requests to wire results: one function per job kind.

The CLI, the Celery tasks, the tests and the benchmarks all call these, so a job runs the same
code path wherever it runs.
"""

from __future__ import annotations

import numpy as np

from . import spec
from .stability import LobeOptions, compute_lobes
from .stability.problem import Progress


def solve_lobes(request: spec.LobeRequest, progress: Progress | None = None) -> spec.LobeResult:
    """Run a lobe request (``millstab.lobes/1``) and return its result (``millstab.lobes-result/1``)."""
    system = spec.system_to_si(request.system, request.operation)
    omega = request.spindle_speed_rpm.values() * 2 * np.pi / 60.0
    options = LobeOptions(
        discretization=request.discretization,
        order=request.order,
        axial_slices=request.axial_slices,
        spectral_map_depths=request.spectral_map_depths,
    )
    lobes = compute_lobes(
        system, omega, request.max_axial_depth_mm * 1e-3, request.method, options, progress
    )
    return spec.lobe_result_from(lobes)
