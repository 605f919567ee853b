"""Speed of the time-domain simulation (``simulate_cut``) against a plain NumPy/Python loop.

1 s of cutting: 17800 rpm, one flute, 20 axial slices, 4 modes (tool x, y, oblique; workpiece),
output at 50 kHz, internal step from the highest mode. Once with the angular surface memory the
stability check needs, once with the dexel walls kept for the surface map. The baseline runs the
same model (same surface memory, same predictor-corrector modal step) as a Python loop over steps
with NumPy over the slices, on a shorter cut, scaled to 1 s; the two agree on the forces.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/simulate.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from solver.simulate.warmup import warm  # noqa: E402
from solver.model import Cut, CutLaw, MillingSystem, ModalSet, Tool  # noqa: E402
from solver.simulate import modal_step, simulate_cut  # noqa: E402


def system() -> MillingSystem:
    tool_modes = ModalSet(
        omega_n=2 * np.pi * np.array([2834.0, 2834.0, 1500.0]),
        zeta=np.array([0.03, 0.03, 0.04]),
        stiffness=np.array([1e7, 1e7, 3e7]),
        direction=np.array([[1, 0, 0], [0, 1, 0], [math.sqrt(0.5), math.sqrt(0.5), 0]]),
    )
    wp = ModalSet(2 * np.pi * np.array([408.0]), np.array([0.02]), np.array([5e6]), np.array([[1.0, 0, 0]]))
    return MillingSystem(
        tool=Tool(diameter=0.008, flutes=1, helix=math.radians(30), pitch=np.array([2 * np.pi])),
        law=CutLaw(K_t=796e6, K_r=168e6, K_a=50e6),
        machine=tool_modes, workpiece=wp,
        cut=Cut(radial_depth=0.008, feed_per_tooth=2e-4, down_milling=True),
    )


def baseline(sys_: MillingSystem, omega: float, depth: float, revolutions: int, S: int, nz: int) -> np.ndarray:
    """The same model as a Python loop over steps (NumPy over slices); returns Fx on the tool."""
    R = sys_.tool.diameter / 2
    dth = 2 * np.pi / S
    dt = dth / omega
    modes = ModalSet.concatenate(sys_.machine, sys_.workpiece)
    side = np.r_[np.ones(sys_.machine.count), -np.ones(sys_.workpiece.count)]
    Phi, G0, G1 = modal_step(modes, dt)
    d = modes.direction
    db = depth / nz
    psi = (np.arange(nz) + 0.5) * db * math.tan(sys_.tool.helix) / R
    phi = np.mod(np.arange(S)[None, :] * dth - psi[:, None], 2 * np.pi)
    st, ex = sys_.cut.immersion_angles(sys_.tool.diameter)
    w = np.zeros_like(phi)
    for sh in (-2 * np.pi, 0, 2 * np.pi):
        w += np.clip(np.minimum(phi + sh + dth / 2, ex) - np.maximum(phi + sh - dth / 2, st), 0, None) / dth
    w = np.minimum(w, 1)
    sn, cs = np.sin(phi), np.cos(phi)
    vf = sys_.cut.feed_per_tooth * omega / (2 * np.pi)
    ramp = 0.1 * revolutions * 2 * np.pi / omega
    surf = np.full((nz, S), R)
    law = sys_.law

    def pos(t):
        return 0.0 if t <= 0 else (0.5 * vf * t * t / ramp if t < ramp else vf * (t - ramp / 2))

    def forces(n, u, v, t, commit):
        b = n % S
        p = (pos(t) + u[0]) * sn[:, b] + u[1] * cs[:, b] + R
        h = p - surf[:, b]
        cut = (h > 0) & (w[:, b] > 0)
        if commit:
            surf[cut, b] = p[cut]
        hh = np.where(cut, h, 0.0)
        sc = w[:, b] * db * cut
        ft, fr, fa = sc * law.K_t * hh, sc * law.K_r * hh, sc * law.K_a * hh
        return np.array([np.sum(-ft * cs[:, b] - fr * sn[:, b]), np.sum(ft * sn[:, b] - fr * cs[:, b]), -fa.sum()])

    z = np.zeros((modes.count, 2))
    F = forces(0, np.zeros(3), np.zeros(3), 0.0, True)
    out = np.empty(revolutions * S)
    for n in range(revolutions * S):
        t1 = (n + 1) * dt
        f0 = side * (d @ F)
        zp = np.einsum("mij,mj->mi", Phi, z) + (G0 + G1) * f0[:, None]
        u = (side * zp[:, 0]) @ d
        v = (side * zp[:, 1]) @ d
        Fp = forces(n + 1, u, v, t1, False)
        f1 = side * (d @ Fp)
        z = np.einsum("mij,mj->mi", Phi, z) + G0 * f0[:, None] + G1 * f1[:, None]
        u = (side * z[:, 0]) @ d
        v = (side * z[:, 1]) @ d
        F = forces(n + 1, u, v, t1, True)
        out[n] = F[0]
    return out


def main() -> None:
    sys_ = system()
    omega = 17800 * 2 * np.pi / 60
    revs = round(17800 / 60)  # 1 s of cutting (296.7 revolutions -> 297)
    depth = 1e-3
    warm()
    simulate_cut(sys_, omega, depth, revolutions=4, axial_slices=20)  # compile every path
    simulate_cut(sys_, omega, depth, revolutions=4, axial_slices=20, surface="angular")
    best = {}
    for surface in ("angular", "dexel"):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            r = simulate_cut(sys_, omega, depth, revolutions=revs, sample_rate=50_000.0,
                             axial_slices=20, surface=surface)
            times.append(time.perf_counter() - t0)
        best[surface] = min(times)
        print(f"simulate_cut {surface:7s}: {best[surface]:.3f} s for {r.time[-1]:.3f} s of cutting "
              f"({r.steps_per_rev} steps/rev, {revs * r.steps_per_rev} steps, 20 slices, 4 modes)")
    S = r.steps_per_rev
    base_revs = 6
    t0 = time.perf_counter()
    fx = baseline(sys_, omega, depth, base_revs, S, 20)
    t_base = (time.perf_counter() - t0) * revs / base_revs
    check = simulate_cut(sys_, omega, depth, revolutions=base_revs, sample_rate=S * 17800 / 60,
                         axial_slices=20, surface="angular", ramp_revolutions=0.6)
    n = min(fx.size, check.force_true.shape[0] - 1)
    diff = np.abs(-check.force_true[1 : n + 1, 0] - fx[:n]).max() / np.abs(fx[:n]).max()
    print(f"plain NumPy/Python loop: {t_base:.1f} s per 1 s of cutting (measured on {base_revs} revolutions); "
          f"max force difference to the kernel {diff:.1e} (relative)")
    for surface, t in best.items():
        print(f"ratio baseline / simulate_cut {surface}: {t_base / t:.0f}x")


if __name__ == "__main__":
    main()
