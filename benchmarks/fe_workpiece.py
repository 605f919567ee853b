"""Finite-element workpiece: solve time, cache, and the assembly against plain scikit-fem.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/fe_workpiece.py``.

Cases
- The seed paper's 140 mm x 10 mm T-bar (100 mm deep, 50 x 20 mm flange, 10 mm quadratic
  hexahedra): assembly, the eigen-solution of 10 modes, and a repeated ``system_to_si`` served
  from the cache.
- Assembly of the same matrices on a coarse mesh (20 mm elements) by ``fe_workpiece.assemble``
  (one scikit-fem integration per distinct element shape, then a scatter) against the baseline,
  scikit-fem's ``asm`` over every element; the matrices are compared too.
- Heat conduction of the T-bar: the thermal response (steady resistance, mean time, slowest mode).

Timings are wall-clock on whatever machine runs this; on a shared machine they are noisy.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver import spec  # noqa: E402
from solver.dynamics.build import assemble_system  # noqa: E402
from solver.dynamics import fe_thermal as ft  # noqa: E402
from solver.dynamics import fe_workpiece as fw  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "app" / "examples" / "simulate_seed_t_bar_140mm.json"
ALU = fw.Material(71.7e9, 0.33, 2810.0, rayleigh_alpha=90.0, rayleigh_beta=1.5e-6)


def _clock(f):
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def main() -> None:
    from skfem import Basis, BilinearForm, ElementHex2, ElementVector, asm
    from skfem.helpers import dot
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    # warm up imports and scikit-fem's first-use costs on a tiny model
    fw.workpiece_modes(fw.TBar(0.02, 0.01, 0.01, base_thickness=0.0, element_size=0.01), ALU, modes_kept=3)

    g = fw.TBar(0.14, 0.01)
    model, t_asm = _clock(lambda: fw.elastic_model(g, ALU))
    modes, t_total = _clock(lambda: fw.workpiece_modes(g, ALU, modes_kept=10))
    print(f"T-bar 140 mm: {model.mesh.nelements} elements, {model.K.shape[0]} free dofs")
    print(f"  assembly {t_asm:.2f} s, 10 modes {t_total:.2f} s, first mode {modes.freq[0]:.1f} Hz")
    req = spec.SimulationRequest.model_validate_json(EXAMPLE.read_text(encoding="utf-8"))
    _, t_first = _clock(lambda: assemble_system(spec.system_to_si(req.system, req.operation)))
    _, t_again = _clock(lambda: assemble_system(spec.system_to_si(req.system, req.operation)))
    print(f"  system_to_si: first {t_first * 1e3:.1f} ms (matrices cached above), again {t_again * 1e3:.2f} ms")

    coarse = fw.TBar(0.14, 0.01, element_size=0.02)
    mesh, sb = fw.mesh_and_basis(coarse)
    lam, mu = lame_parameters(ALU.youngs_modulus, ALU.poisson_ratio)

    @BilinearForm
    def mass(u, v, w):
        return ALU.density * dot(u, v)

    forms = (linear_elasticity(lam, mu), mass)
    (K, M), t_fast = _clock(lambda: fw.assemble(mesh, sb, forms, vector=True))

    def plain():
        vb = Basis(mesh, ElementVector(ElementHex2()))
        return asm(forms[0], vb), asm(forms[1], vb)

    (K0, M0), t_plain = _clock(plain)
    err = max(abs(K - K0).max() / abs(K0).max(), abs(M - M0).max() / abs(M0).max())
    print(f"assembly, {mesh.nelements} elements (20 mm): shape-reuse {t_fast:.3f} s, plain scikit-fem "
          f"{t_plain:.2f} s, ratio {t_plain / t_fast:.0f}x, max relative difference {err:.1e}")

    r, t_heat = _clock(lambda: ft.thermal_response(g, ALU))
    print(f"heat conduction T-bar: {t_heat:.2f} s; R = {r.resistance:.3f} K/W, mean time {r.mean_time:.1f} s, "
          f"slowest mode {r.slowest_time_constant:.1f} s")
    print(json.dumps({"assembly_s": t_asm, "modes_s": t_total, "cached_ms": t_again * 1e3,
                      "assembly_ratio": t_plain / t_fast, "freq1_hz": float(modes.freq[0])}))


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
