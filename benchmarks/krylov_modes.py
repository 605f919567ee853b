"""Lobes of a finite-element workpiece with many modes: cost against the number of modes, krylov
against the dense time-domain methods (sdm, fdm), and where the dense ones stop.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/krylov_modes.py [--modes 10,25,50,100,200,500,1000]
[--html plot.html] [--svg docs/krylov_modes.svg]``.

The system is ``app/examples/lobes_seed_t_bar_60mm.json`` with the bar raised to 140 mm (the
seed paper's supple T-bar, 10 mm quadratic hexahedra, about 8000 dofs) and ``modes_kept`` set to
each count; 100 speeds 15000-20000 rpm; krylov at 130 steps per tooth (the resolution the warning
asks for in this band), sdm and fdm (first order, the same map as krylov) at 40 steps on the
first 10 speeds while their time stays under ``--dense-budget`` seconds.

Printed: a table of modes kept (after those without motion at the cut point are dropped), the
finite-element solve, krylov's time on 100 speeds and its smallest limit, and the dense
methods' time per speed and their smallest limit on the first 10 speeds next to krylov's on the
same speeds (at 40 steps: the same discretization), with the ratio of dense to krylov time per
speed. Timings are wall-clock on whatever machine runs this, with the CPU seconds of this
process beside the finite-element solve and krylov's 100 speeds (on a loaded machine the wall time
is the CPU time stretched by the share of a core the process got). ``--svg`` writes the cost per
speed against the number of modes as a small static plot (the one in ``docs/lobes.md``).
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


def cpu_timed(f):
    t, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - t, time.process_time() - c


def svg_plot(rows: list[dict], path: str) -> None:
    """Seconds per speed against modes, log-log, as a self-contained SVG (no plotting library)."""
    import math

    series = [("krylov, 130 steps", "#1f77b4", [(r["modes"], r["krylov130_s"] / 100) for r in rows]),
              ("krylov, 40 steps", "#17becf", [(r["modes"], r["krylov40_s"] / 10) for r in rows]),
              ("sdm, 40 steps", "#d62728", [(r["modes"], r["sdm_s"] / 10) for r in rows if r["sdm_s"] is not None]),
              ("fdm, 40 steps", "#ff7f0e", [(r["modes"], r["fdm_s"] / 10) for r in rows if r["fdm_s"] is not None]),
              ("finite-element solve (whole)", "#7f7f7f", [(r["modes"], r["fe_s"]) for r in rows])]
    pts = [p for _, _, ps in series for p in ps]
    x0, x1 = math.log10(min(p[0] for p in pts)) - 0.1, math.log10(max(p[0] for p in pts)) + 0.1
    y0 = math.floor(math.log10(min(p[1] for p in pts)))
    y1 = math.ceil(math.log10(max(p[1] for p in pts)))
    W, H, L, B = 700, 400, 70, 50

    def xy(m, s):
        return (L + (math.log10(m) - x0) / (x1 - x0) * (W - L - 260),
                H - B - (math.log10(s) - y0) / (y1 - y0) * (H - B - 20))

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
           f'<rect x="0" y="0" width="{W}" height="{H}" fill="white"/>']
    for e in range(y0, y1 + 1):
        _, y = xy(10 ** x0, 10.0 ** e)
        out.append(f'<line x1="{L}" y1="{y:.1f}" x2="{W - 260}" y2="{y:.1f}" stroke="#ddd"/>'
                   f'<text x="{L - 6}" y="{y + 4:.1f}" text-anchor="end">1e{e}</text>')
    for m in (10, 30, 100, 300, 1000):
        if x0 <= math.log10(m) <= x1:
            x, _ = xy(m, 10.0 ** y0)
            out.append(f'<line x1="{x:.1f}" y1="20" x2="{x:.1f}" y2="{H - B}" stroke="#ddd"/>'
                       f'<text x="{x:.1f}" y="{H - B + 16}" text-anchor="middle">{m}</text>')
    out.append(f'<text x="{(L + W - 260) / 2}" y="{H - 10}" text-anchor="middle">modes (tool + workpiece)</text>')
    out.append(f'<text x="16" y="{(H - B) / 2}" text-anchor="middle" transform="rotate(-90 16 {(H - B) / 2})">'
               'seconds per speed (FE: per solve)</text>')
    for i, (name, colour, ps) in enumerate(series):
        if not ps:
            continue
        d = " ".join(f"{x:.1f},{y:.1f}" for x, y in (xy(*p) for p in ps))
        out.append(f'<polyline points="{d}" fill="none" stroke="{colour}" stroke-width="2"/>')
        out += [f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3" fill="{colour}"/>' for x, y in (xy(*p) for p in ps)]
        out.append(f'<line x1="{W - 250}" y1="{30 + 18 * i}" x2="{W - 230}" y2="{30 + 18 * i}" stroke="{colour}" '
                   f'stroke-width="2"/><text x="{W - 225}" y="{34 + 18 * i}">{name}</text>')
    out.append("</svg>")
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", default="10,25,50,100,200,500,1000")
    ap.add_argument("--dense-budget", type=float, default=60.0, help="Stop a dense method past this time [s].")
    ap.add_argument("--dense-max-kept", type=int, default=100, help="Run the dense methods up to this many modes kept.")
    ap.add_argument("--html", default=None)
    ap.add_argument("--svg", default=None, help="Write the cost plot as a static SVG here.")
    args = ap.parse_args()
    counts = [int(v) for v in args.modes.split(",")]
    stop10 = 15000 + 9 * (20000 - 15000) / 99  # the first 10 of the 100 speeds
    # warm-up: numba kernels of every method
    for m in ("krylov", "sdm", "fdm"):
        solve_lobes(request(4, m, 2, 20))
    rows = []
    dense_on = {"sdm": True, "fdm": True}
    print("kept  modes  FE[s] (CPU)  krylov130 100 speeds[s] (CPU)  min[mm] | krylov40 10 sp.[s] min[mm] | "
          "sdm40[s] min[mm] | fdm40[s] min[mm] | dense/krylov per speed")
    for n in counts:
        fe._eigen.cache_clear()
        fe.elastic_model.cache_clear()
        r0 = request(n, "krylov", 2, 40)
        system, fe_s, fe_cpu = cpu_timed(lambda: assemble_system(spec.system_to_si(r0.system, r0.operation)))
        modes = system.machine.count + system.workpiece.count
        k130, k130_s, k130_cpu = cpu_timed(lambda: solve_lobes(request(n, "krylov", 100, 130)))
        k40, k40_s = timed(lambda: solve_lobes(request(n, "krylov", 10, 40, stop10)))
        row = {"kept": n, "modes": modes, "fe_s": fe_s, "fe_cpu": fe_cpu, "krylov130_s": k130_s,
               "krylov130_cpu": k130_cpu, "krylov130_min": smallest(k130),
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
        print(f"{n:4d} {modes:6d} {fe_s:6.1f} ({fe_cpu:5.1f}) {k130_s:12.1f} ({k130_cpu:5.1f})       {row['krylov130_min']:7.3f} | "
              f"{k40_s:9.2f}      {row['krylov40_min']:7.3f} | {fmt(row['sdm_s'])} {fmt(row['sdm_min'], '{:7.3f}')} | "
              f"{fmt(row['fdm_s'])} {fmt(row['fdm_min'], '{:7.3f}')} | {ratio}", flush=True)
    if args.svg:
        svg_plot(rows, args.svg)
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
