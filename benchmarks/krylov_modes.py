"""Lobes of a finite-element workpiece with many modes: cost against the number of modes, krylov
against the dense time-domain methods (sdm, fdm), and where the dense ones stop.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/krylov_modes.py [--modes 10,25,50,100,200,500,1000]
[--html plot.html]``.

The system is ``app/examples/lobes_seed_t_bar_60mm.json`` with the bar raised to 140 mm (the
seed paper's supple T-bar, 10 mm quadratic hexahedra, about 8000 dofs) and ``modes_kept`` set to
each count; 100 speeds 15000-20000 rpm; krylov at 130 steps per tooth (the resolution the warning
asks for in this band), sdm and fdm (first order, the same map as krylov) at 40 steps on the
first 10 speeds while their time stays under ``--dense-budget`` seconds.

Printed: a table of modes kept (after those without motion at the cut point are dropped), the
finite-element solve, krylov's time on 100 speeds and its smallest limit, and the dense
methods' time per speed and their smallest limit on the first 10 speeds next to krylov's on the
same speeds (at 40 steps: the same discretization), with the ratio of dense to krylov time per
speed. Timings are wall-clock on whatever machine runs this; on a shared machine they are noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver import spec  # noqa: E402
from solver.dynamics.build import assemble_system  # noqa: E402
from solver.api import solve_lobes  # noqa: E402
from solver.dynamics import fe_workpiece as fe  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "app" / "examples" / "lobes_seed_t_bar_60mm.json"


def request(modes_kept: int, method: str, count: int, discretization: int, stop: float = 20000.0) -> spec.LobeRequest:
    data = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"]["geometry"]["bar_height_mm"] = 140
    data["system"]["workpiece"]["modes_kept"] = modes_kept
    data["spindle_speed_rpm"] = {"start": 15000, "stop": stop, "count": count}
    data["method"] = method
    data["discretization"] = discretization
    data.pop("spectral_map_depths", None)
    return spec.LobeRequest.model_validate(data)


def smallest(result: spec.LobeResult) -> float:
    lim = [b.axial_depth_limit_mm for b in result.boundary if b.axial_depth_limit_mm is not None]
    return min(lim) if lim else float("nan")


def timed(f):
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", default="10,25,50,100,200,500,1000")
    ap.add_argument("--dense-budget", type=float, default=60.0, help="Stop a dense method past this time [s].")
    ap.add_argument("--dense-max-kept", type=int, default=100, help="Run the dense methods up to this many modes kept.")
    ap.add_argument("--html", default=None)
    args = ap.parse_args()
    counts = [int(v) for v in args.modes.split(",")]
    stop10 = 15000 + 9 * (20000 - 15000) / 99  # the first 10 of the 100 speeds
    # warm-up: numba kernels of every method
    for m in ("krylov", "sdm", "fdm"):
        solve_lobes(request(4, m, 2, 20))
    rows = []
    dense_on = {"sdm": True, "fdm": True}
    print("kept  modes  FE[s]  krylov130 100 speeds[s]  min[mm] | krylov40 10 sp.[s] min[mm] | "
          "sdm40[s] min[mm] | fdm40[s] min[mm] | dense/krylov per speed")
    for n in counts:
        fe._eigen.cache_clear()
        fe.elastic_model.cache_clear()
        t0 = time.perf_counter()
        req = request(n, "krylov", 2, 40)
        system = assemble_system(spec.system_to_si(req.system, req.operation))
        fe_s = time.perf_counter() - t0
        modes = system.machine.count + system.workpiece.count
        k130, k130_s = timed(lambda: solve_lobes(request(n, "krylov", 100, 130)))
        k40, k40_s = timed(lambda: solve_lobes(request(n, "krylov", 10, 40, stop10)))
        row = {"kept": n, "modes": modes, "fe_s": fe_s, "krylov130_s": k130_s, "krylov130_min": smallest(k130),
               "krylov40_s": k40_s, "krylov40_min": smallest(k40)}
        for m in ("sdm", "fdm"):
            if dense_on[m] and n <= args.dense_max_kept:
                r, s = timed(lambda: solve_lobes(request(n, m, 10, 40, stop10)))
                row[f"{m}_s"], row[f"{m}_min"] = s, smallest(r)
                dense_on[m] = s < args.dense_budget
            else:
                row[f"{m}_s"], row[f"{m}_min"] = None, None
        rows.append(row)

        def fmt(v, f="{:7.2f}"):
            return "   --  " if v is None else f.format(v)

        ratio = "" if row["sdm_s"] is None else f"sdm {row['sdm_s'] / k40_s:.1f}x"
        if row["fdm_s"] is not None:
            ratio += f", fdm {row['fdm_s'] / k40_s:.1f}x"
        print(f"{n:4d} {modes:6d} {fe_s:6.1f} {k130_s:12.1f}              {row['krylov130_min']:7.3f} | "
              f"{k40_s:9.2f}      {row['krylov40_min']:7.3f} | {fmt(row['sdm_s'])} {fmt(row['sdm_min'], '{:7.3f}')} | "
              f"{fmt(row['fdm_s'])} {fmt(row['fdm_min'], '{:7.3f}')} | {ratio}", flush=True)
    if args.html:
        import plotly.graph_objects as go

        fig = go.Figure()
        x = [r["modes"] for r in rows]
        fig.add_trace(go.Scatter(x=x, y=[r["krylov40_s"] / 10 for r in rows], name="krylov (40 steps)", mode="lines+markers"))
        for m in ("sdm", "fdm"):
            pts = [(r["modes"], r[f"{m}_s"] / 10) for r in rows if r[f"{m}_s"] is not None]
            fig.add_trace(go.Scatter(x=[p[0] for p in pts], y=[p[1] for p in pts], name=f"{m} (40 steps)", mode="lines+markers"))
        fig.update_layout(xaxis=dict(type="log", title="modes"), yaxis=dict(type="log", title="seconds per speed"),
                          title="Lobe cost against the number of modes (140 mm T-bar)")
        Path(args.html).write_text(fig.to_html(include_plotlyjs=True, full_html=True), encoding="utf-8")


if __name__ == "__main__":
    main()
