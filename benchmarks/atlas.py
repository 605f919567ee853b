"""Stability atlas of the wall of docs/spec/atlas.md: cost, and the physics along the path.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/atlas.py``.

The request is ``app/examples/atlas_wall.json``: a 120 x 40 mm aluminium wall, 3 mm thick,
clamped at its bottom face, thinned to 1.5 mm by two full-height 0.75 mm passes (one per face),
9 stations per pass (18 in all), 80 speeds 6000-24000 rpm, a 2834 Hz spindle mode pair, ``auto``
(semi-discretization for these 6 modes), 40 steps per tooth.

Printed
- the atlas's wall time (target <= 60 s) and, as the baseline measured in the same run, the
  time of one station's lobes alone (``solve_lobes`` on its reported modes) and one station's
  finite-element solve alone, so that the atlas's cost reads as (FE + lobes) per station;
- per station: wall thickness, first wall frequency, the plate-strip frequency of that thickness
  (uniform states only: the pass's ends), the smallest limit;
- at the three uniform states, the first three frequencies by element removal against a fresh
  mesh of the remaining wall (target: within 1 %);
- for the first and the last station, whether the atlas's lobes equal those of a lobe request
  written from the station's reported modes;
- per pass, the best speed and its margin.

Timings are wall-clock on whatever machine runs this; on a shared machine they are noisy.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver import spec  # noqa: E402
from solver.api import solve_lobes  # noqa: E402
from solver.atlas.core import path_mesh, solve_atlas, stations, wall_and_material  # noqa: E402
from solver.atlas.spec import AtlasRequest  # noqa: E402
from solver.dynamics import fe_workpiece as fe  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "app" / "examples" / "atlas_wall.json"


def plate_strip_hz(t: float, height: float, m: fe.Material) -> float:
    """Cantilever plate strip: f = (1.8751^2 / (2 pi H^2)) sqrt(D / (rho t)), D = E t^3 / (12 (1 - nu^2))."""
    D = m.youngs_modulus * t**3 / (12 * (1 - m.poisson_ratio**2))
    return 1.87510407**2 / (2 * math.pi * height**2) * math.sqrt(D / (m.density * t))


def station_lobe_request(req: AtlasRequest, station: dict, radial_mm: float) -> spec.LobeRequest:
    data = {
        "system": {"tool": req.system.tool.model_dump(), "cutting": req.system.cutting.model_dump(),
                   "machine": {"modes": station["machine_modes"] + station["workpiece_modes"]}},
        "operation": {"radial_depth_mm": radial_mm, "feed_per_tooth_mm": req.operation.feed_per_tooth_mm,
                      "milling": req.operation.milling},
        "spindle_speed_rpm": req.spindle_speed_rpm.model_dump(), "max_axial_depth_mm": req.max_axial_depth_mm,
        "method": req.method, "discretization": req.discretization,
    }
    return spec.LobeRequest.model_validate(data)


def main() -> None:
    req = AtlasRequest.model_validate(json.loads(EXAMPLE.read_text(encoding="utf-8")))
    # warm-up outside the timing: the numba kernels and the element matrices of the mesh shapes
    warm = AtlasRequest.model_validate({**json.loads(EXAMPLE.read_text()), "stations": [0],
                                        "spindle_speed_rpm": {"start": 6000, "stop": 24000, "count": 2}})
    solve_atlas(warm)

    t0 = time.perf_counter()
    result = solve_atlas(req)
    atlas_s = time.perf_counter() - t0
    res = json.loads(result.model_dump_json())
    n = len(res["stations"])

    wall, material = wall_and_material(req)
    st = stations(req)
    mesh = path_mesh(req, st)
    contact = fe.Contact(1, 1, (0.0, 0.0, 0.0), 0.006, (-wall.height, 0.0))
    t1 = time.perf_counter()
    fe.in_process_modes(wall, material, st[-1].removed, contact, mesh=mesh, modes_kept=req.system.workpiece.modes_kept)
    fe_s = time.perf_counter() - t1
    last = res["stations"][-1]
    t2 = time.perf_counter()
    lobes_last = solve_lobes(station_lobe_request(req, last, req.toolpath.passes[-1].radial_depth_mm))
    lobes_s = time.perf_counter() - t2

    print(f"atlas: {n} stations x {req.spindle_speed_rpm.count} speeds in {atlas_s:.1f} s "
          f"(target <= 60 s); method {res['stations'][0]['lobes']['method']}, "
          f"{len(res['stations'][0]['workpiece_modes'])} + {len(res['stations'][0]['machine_modes'])} modes")
    print(f"baseline, one station alone: FE solve {fe_s:.2f} s + lobes {lobes_s:.2f} s; "
          f"{n} x that = {n * (fe_s + lobes_s):.1f} s; atlas / baseline = {atlas_s / (n * (fe_s + lobes_s)):.2f}")

    print("\npass station  x[mm]  wall[mm]  f1[Hz]  plate strip[Hz]  min limit[mm]")
    uniform = {(0, 0), (0, req.toolpath.stations_per_pass - 1), (1, req.toolpath.stations_per_pass - 1)}
    for s in res["stations"]:
        f1 = s["workpiece_modes"][0]["frequency_hz"]
        strip = (f"{plate_strip_hz(s['wall_thickness_mm'] * 1e-3, wall.height, material):8.0f} "
                 f"({f1 / plate_strip_hz(s['wall_thickness_mm'] * 1e-3, wall.height, material) - 1:+.2%})"
                 if (s["pass"], s["index"]) in uniform else " " * 17)
        lim = [b["axial_depth_limit_mm"] for b in s["lobes"]["boundary"] if b["axial_depth_limit_mm"] is not None]
        print(f"{s['pass']:4d} {s['index']:7d} {s['position_mm'][0]:6.1f} {s['wall_thickness_mm']:8.2f} "
              f"{f1:7.0f}  {strip}  {min(lim) if lim else float('nan'):8.3f}")

    print("\nelement removal against a fresh mesh of the remaining wall (first three frequencies):")
    for label, removed, left in (("uncut, 3 mm", (), 3.0), ("after pass 0, 2.25 mm", st[8].removed, 2.25),
                                 ("after pass 1, 1.5 mm", st[-1].removed, 1.5)):
        a = fe.in_process_modes(wall, material, removed, contact, mesh=mesh, modes_kept=3).all_freq[:3]
        b = fe.in_process_modes(fe.Wall(wall.length, wall.height, left * 1e-3), material, (), contact,
                                modes_kept=3).all_freq[:3]
        print(f"  {label:24s} removal {np.round(a, 1)} Hz, fresh {np.round(b, 1)} Hz, "
              f"largest difference {np.max(np.abs(a / b - 1)):.3%}")

    first = spec.LobeResult.model_validate(res["stations"][0]["lobes"])
    again = solve_lobes(station_lobe_request(req, res["stations"][0], req.toolpath.passes[0].radial_depth_mm))
    print(f"\nstation lobes equal `millstab lobes` on its reported modes: first "
          f"{first.boundary == again.boundary}, last {last['lobes']['boundary'] == json.loads(lobes_last.model_dump_json())['boundary']}")
    for p in res["passes"]:
        print(f"pass {p['pass']}: best speed {p['best_speed_rpm']:.0f} rpm, margin {p['margin']:.3f}")


if __name__ == "__main__":
    main()
