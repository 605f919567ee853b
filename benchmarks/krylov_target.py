"""The large-system target case: the 140 mm T-bar with 1000 modes kept through ``krylov``.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/krylov_target.py [--cli] [--order 1]``.

The request is ``app/examples/lobes_seed_t_bar_60mm.json`` with the bar raised to 140 mm,
``modes_kept`` 1000 (plus the spindle pair), 100 speeds 15000-20000 rpm, ``krylov`` at 130 steps
per tooth (the discretization the resolution warning asks for in this band). Printed, for 1000
and for 500 modes kept: the finite-element solve (meshing, assembly and the modal solve, caches
cleared first), the lobes on the modes it gives, their sum, and the smallest limit; then the
relative difference of the smallest limits. The baseline, measured in the same run, is the
spectrum slicing the modal solve replaced: ARPACK (``scipy.sparse.linalg.eigsh``) about each
shift on SuperLU's default threshold-pivoted factorisation. ``--cli`` also times the command
``millstab lobes`` itself on the 1000-mode request (a fresh process: start-up, kernel loading
from numba's cache, the finite-element solve and the lobes). Wall-clock times on whatever
machine runs this; on a shared machine they are noisy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from solver.dynamics.build import assemble_system  # noqa: E402
from solver import spec  # noqa: E402
from solver.api import solve_lobes  # noqa: E402
from solver.dynamics import fe_workpiece as fe  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from krylov_modes import request, smallest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def clear_caches() -> None:
    for f in (fe._eigen, fe.elastic_model, fe.mesh_and_basis, fe._region_cached):
        f.cache_clear()


def run(modes_kept: int, order: int) -> dict:
    req = request(modes_kept, "krylov", 100, 130)
    req = req.model_copy(update={"order": order})
    clear_caches()
    t0, c0 = time.perf_counter(), time.process_time()
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    fe_s, fe_cpu = time.perf_counter() - t0, time.process_time() - c0
    t1, c1 = time.perf_counter(), time.process_time()
    result = solve_lobes(req)  # the finite-element solution now comes from the cache
    lobes_s, lobes_cpu = time.perf_counter() - t1, time.process_time() - c1
    return {"kept": modes_kept, "modes": system.machine.count + system.workpiece.count, "fe_s": fe_s,
            "fe_cpu": fe_cpu, "lobes_s": lobes_s, "lobes_cpu": lobes_cpu, "min_mm": smallest(result),
            "warnings": result.warnings}


def arpack_slicing(K, M, count: int) -> np.ndarray:
    """The previous modal solve: ARPACK about each shift, threshold-pivoted SuperLU factors."""
    n = K.shape[0]

    def nearest(sigma, k):
        A = sp.csc_matrix(K - sigma * M)
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        op = spla.LinearOperator(K.shape, matvec=lu.solve, dtype=float)
        return spla.eigsh(K, k=k, M=M, sigma=sigma, which="LM", OPinv=op, v0=np.full(n, 1 / math.sqrt(n)),
                          ncv=2 * k + 1)[0]

    w2 = np.sort(nearest(0.0, fe.SLICE_MODES))
    while w2.size < count:
        top, k = w2[-1], fe.SLICE_MODES
        step = 0.4 * k * (w2[-1] - w2[-k // 2]) / (k // 2 - 1)
        while True:
            e = nearest(top + step, k)
            if e.min() <= top * (1 + 1e-9):
                break
            step *= 0.5
        new = (e > top * (1 + 1e-9)) & (e <= 2 * (top + step) - e.min())
        w2 = np.concatenate([w2, np.sort(e[new])])
    return np.sqrt(w2[:count])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cli", action="store_true", help="Also time `millstab lobes` in a fresh process.")
    ap.add_argument("--order", type=int, default=1, choices=(1, 2))
    ap.add_argument("--no-baseline", action="store_true", help="Skip the previous modal solve.")
    args = ap.parse_args()
    solve_lobes(request(4, "krylov", 2, 20))  # warm-up: numba kernels
    rows = [run(1000, args.order), run(500, args.order)]
    print(f"krylov order {args.order}, 130 steps per tooth, 100 speeds 15000-20000 rpm")
    print("wall-clock seconds (CPU seconds of this process in brackets: on a loaded machine the wall")
    print("time is the CPU time stretched by the share of a core the process got)")
    print("kept  modes  FE solve [s]    lobes [s]      total [s]      smallest limit [mm]")
    for r in rows:
        print(f"{r['kept']:4d} {r['modes']:6d}  {r['fe_s']:6.1f} ({r['fe_cpu']:5.1f})  {r['lobes_s']:6.1f} ({r['lobes_cpu']:5.1f})  "
              f"{r['fe_s'] + r['lobes_s']:6.1f} ({r['fe_cpu'] + r['lobes_cpu']:5.1f})  {r['min_mm']:.4f}")
    diff = rows[0]["min_mm"] / rows[1]["min_mm"] - 1
    print(f"smallest limit, 1000 against 500 modes kept: {100 * diff:+.3f} %")
    if rows[0]["warnings"]:
        print("warnings (1000 modes):", *rows[0]["warnings"], sep="\n  ")
    if not args.no_baseline:
        alu = fe.Material(71.7e9, 0.33, 2810.0, 90.0, 1.5e-6)
        m = fe.elastic_model(fe.TBar(0.140, 0.010, 0.100, 0.050, 0.020), alu)
        t, c = time.perf_counter(), time.process_time()
        new = fe.lowest_modes(m.K, m.M, 1000)[0]
        new_s, new_cpu = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        old = arpack_slicing(m.K, m.M, 1000)
        old_s, old_cpu = time.perf_counter() - t, time.process_time() - c
        print(f"modal solve of 1000 modes ({m.K.shape[0]} dofs): {new_s:.1f} s ({new_cpu:.1f} CPU); previous "
              f"(ARPACK slices, threshold pivoting) {old_s:.1f} s ({old_cpu:.1f} CPU): {old_cpu / new_cpu:.1f} x "
              f"in CPU time; largest frequency difference {np.abs(new / old - 1).max():.1e} relative")
    if args.cli:
        req = request(1000, "krylov", 100, 130).model_copy(update={"order": args.order})
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "t_bar_140mm_1000_modes.json"
            path.write_text(json.dumps(req.model_dump(mode="json")), encoding="utf-8")
            t = time.perf_counter()
            usage = os.times()
            command = [sys.executable, "-m", "app.cli.main", "lobes", str(path), "--out", str(Path(tmp) / "out.json")]
            subprocess.run(command, cwd=ROOT, check=True, stderr=subprocess.DEVNULL)
            after = os.times()
            cpu = (after.children_user - usage.children_user) + (after.children_system - usage.children_system)
            print(f"millstab lobes (fresh process, 1000 modes kept): {time.perf_counter() - t:.1f} s wall, "
                  f"{cpu:.1f} s CPU")


if __name__ == "__main__":
    main()
