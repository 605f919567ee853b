"""Cost of a simulation along a pass against the same run on a fixed workpiece.

The example ``app/examples/simulate_wall_pass.json`` (an 80 x 25 x 3 mm wall, 290 revolutions at
23400 rpm, the wall's modes updated every 20 revolutions: 15 updates, 6 removal fronts) run
along its pass, then the same request on a fixed workpiece with the first update's modes (the
baseline: one plain ``simulate_cut``). Printed: the time of each (in this process, after a
warm-up that compiles the kernels and integrates the element shapes), the shares of the
finite-element states and of the kernel, and the ratio. Also with updates every 10 and 40
revolutions. Then the machine following its axes along the pass (``toolpath.machine``): modes
measured at two positions (the example's, softening from 2834 to 2000 Hz along x), and the
multi-body machine of ``solver.dynamics.multibody.seed_machine``, against the fixed machine.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/simulate_along_path.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import copy  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from solver import spec  # noqa: E402
from solver.api import solve_simulation  # noqa: E402
from solver.dynamics import fe_workpiece as fe  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "app" / "examples" / "simulate_wall_pass.json"


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    solve_simulation(spec.SimulationRequest.model_validate(body))  # kernels, the mesh's element shapes

    fe_time = [0.0]
    solve = fe.solve_state

    def counted(*a, **k):
        out, dt = timed(lambda: solve(*a, **k))
        fe_time[0] += dt
        return out

    fe.solve_state = counted
    try:
        for every in (10, 20, 40):
            req = copy.deepcopy(body)
            req["toolpath"]["update_every_revolutions"] = every
            fe_time[0] = 0.0
            res, t_path = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(req)))
            n = len(res.path_segments)
            chatter_from = next((s.position_mm[0] for s in res.path_segments if s.chatter), None)
            print(f"along the pass, update every {every:3d} rev: {t_path:6.2f} s  ({n} updates, "
                  f"finite-element states {fe_time[0]:5.2f} s, kernel and the rest {t_path - fe_time[0]:5.2f} s; "
                  f"chatter from x = {chatter_from} mm)")
            if every == 20:
                first = res.path_segments[0].workpiece_modes
                fixed = copy.deepcopy(body)
                del fixed["toolpath"]
                fixed["system"]["workpiece"] = {"modes": [m.model_dump() for m in first]}
                base, t_base = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(fixed)))
                print(f"fixed workpiece (the first update's modes): {t_base:6.2f} s  (stable: {base.stable})")
                print(f"ratio along the pass / fixed workpiece: {t_path / t_base:.1f}")
        req = copy.deepcopy(body)
        req["thermal"] = {"heat_fraction": 0.3, "expansion": True}
        req["toolpath"]["workpiece"]["material"]["expansion_coefficient_per_k"] = 2.3e-5
        solve_simulation(spec.SimulationRequest.model_validate(req))  # the heat matrices' element shapes
        plain, t_plain = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(body)))
        res, t_heat = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(req)))
        edge = [s.edge_temperature_degc for s in res.path_segments]
        disp = [s.thermal_displacement_um[1] for s in res.path_segments]
        print(f"with the heat field and expansion: {t_heat:6.2f} s against {t_plain:6.2f} s without "
              f"(ratio {t_heat / t_plain:.2f}); edge temperature {min(edge):.1f}-{max(edge):.1f} degC, "
              f"thermal displacement y {min(disp):.2f}-{max(disp):.2f} um")
    finally:
        fe.solve_state = solve
    machines(body)


def machines(body: dict) -> None:
    """The example with the machine following its axes, against the fixed machine."""
    from solver.atlas.spec import MultibodySpec
    from solver.dynamics.multibody import TOOL_TIP, seed_machine

    modes = body["system"]["machine"]["modes"]
    measured = {"positions": [{"axes_mm": {"x": -5.0}, "modes": modes},
                              {"axes_mm": {"x": 35.0}, "modes": [dict(m, frequency_hz=2000.0) for m in modes]}]}
    multibody = {"multibody": MultibodySpec.from_model(seed_machine(), *TOOL_TIP).model_dump()}
    _, t_fixed = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(body)))
    print(f"fixed machine: {t_fixed:6.2f} s")
    for name, machine in (("measured positions", measured), ("multi-body (seed machine)", multibody)):
        req = copy.deepcopy(body)
        req["toolpath"]["machine"] = machine
        res, t = timed(lambda: solve_simulation(spec.SimulationRequest.model_validate(req)))
        counts = sorted({len(s.machine_modes) for s in res.path_segments})
        f0 = [s.machine_modes[0].frequency_hz for s in res.path_segments]
        chatter_from = next((s.position_mm[0] for s in res.path_segments if s.chatter), None)
        print(f"machine along the pass, {name}: {t:6.2f} s (ratio {t / t_fixed:.2f}; {counts} machine modes, "
              f"internal step {res.internal_step_s * 1e6:.2f} us; first machine mode {f0[0]:.0f}-{f0[-1]:.0f} Hz; "
              f"chatter from x = {chatter_from} mm)")


if __name__ == "__main__":
    main()
