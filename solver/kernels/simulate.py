"""Time-domain milling kernel: surface memory, chip thickness, forces, modal integration, dexels.

The model is the seed paper's (section 3.4): the uncut chip thickness is the distance, along the
radial direction of the cutting edge, between the edge and the workpiece surface left by the
earlier passes (eqs. 10-11), not a delay term; the forces per unit axial length are the linear
law scaled by the temperature factor (eqs. 8-9, 12-13); the surface is renewed by the cutting edge
path including tool and workpiece deformation (eqs. 17-19). The surface is kept as an angular
memory per axial slice (Tlusty's regenerative simulation): bin ``b`` of slice ``k`` holds the
radial coordinate, along n = (sin phi, cos phi), of the last cut made at the immersion angle
phi = b dtheta - psi_k. A tooth cuts a chip h = (c + u).n + R_j - s_b when that is positive and
then lowers the surface to its own path; when h <= 0 it is out of the material and the surface
is left as it is, so a later tooth meets a surface older than one tooth period (multiple
regeneration).

Conventions (Altintas, *Manufacturing Automation*, ch. 2-3): x feed, y normal, phi clockwise
from +y. Forces ON THE TOOL per slice: Fx = -Ft cos phi - Fr sin phi, Fy = Ft sin phi - Fr cos
phi, Fz = -Fa. Tool modes are driven by d.F, workpiece modes by -d.F; the chip sees the relative
displacement u = u_tool - u_workpiece.

Each modal oscillator is advanced exactly over a step for a force varying linearly in the step
(first-order-hold exponential integrator, Nigam & Jennings 1969, "Calculation of response
spectra from strong-motion earthquake records", BSSA 59(2):909-922): unconditionally stable and
free of numerical damping or energy drift. The coupling with the cut is one predictor-corrector
pass per step: a zero-order-hold predictor gives the state at the end of the step, the forces
there (without touching the surface), then the first-order-hold corrector and the final forces,
which commit the new surface.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

#: kernel status codes
OK = 0
NON_FINITE = 1


@jit
def cut_forces(
    n, S, flute_offset, flute_radius, sinphi, cosphi, window, surf, db, coef, factor,
    pd_coef, v_cut, cx, ux, uy, vx, vy, commit, chips, force,
):
    """Forces on the tool from every flute and slice at step ``n`` (seed paper eqs. 10-13).

    Parameters
    ----------
    n : int
        Step index; flute j sits on angle bin (n + flute_offset[j]) mod S.
    S : int
        Angle bins (steps) per revolution.
    flute_offset : int64[nf]
        Angular position of each flute in bins.
    flute_radius : float64[nf]
        Edge radius of each flute, runout included [m].
    sinphi, cosphi : float64[nz, S]
        sin and cos of the immersion angle of each bin of each slice.
    window : float64[nz, S]
        Fraction of each bin's angular span [phi - dtheta/2, phi + dtheta/2] that lies between the
        entry and exit angles: the boundary bins weigh their share, so that the immersion is
        resolved below the step (midpoint rule on the exact window).
    surf : float64[nz, S]
        Surface memory [m] (updated when ``commit``).
    db : float
        Slice thickness [m].
    coef : float64[6]
        K_t, K_r, K_a [N/m^2], K_te, K_re, K_ae [N/m].
    factor : float
        Temperature factor (c T)^(-b) of eq. (9) [-].
    pd_coef, v_cut : float
        Process damping coefficient C [N/m] and cutting speed [m/s].
    cx : float
        Nominal tool-centre position along the feed [m].
    ux, uy, vx, vy : float
        Relative tool-workpiece displacement [m] and velocity [m/s].
    commit : bool
        Lower the surface to the edge path where the edge cuts.
    chips : float64[nf]
        Out: largest chip thickness of each flute over the slices [m].
    force : float64[4]
        Out: Fx, Fy, Fz on the tool [N] and the cutting power Ft V [W].
    """
    nz = surf.shape[0]
    nf = flute_offset.size
    fx = 0.0
    fy = 0.0
    fz = 0.0
    power = 0.0
    for j in range(nf):
        chips[j] = 0.0
        b = (n + flute_offset[j]) % S
        rj = flute_radius[j]
        for k in range(nz):
            wgt = window[k, b]
            if wgt == 0.0:
                continue
            s = sinphi[k, b]
            c = cosphi[k, b]
            pos = (cx + ux) * s + uy * c + rj
            h = pos - surf[k, b]
            if h <= 0.0:
                continue
            if commit:
                surf[k, b] = pos
            scale = wgt * factor * db
            ft = scale * (coef[0] * h + coef[3])
            fr = scale * (coef[1] * h + coef[4])
            fa = scale * (coef[2] * h + coef[5])
            if pd_coef > 0.0:
                # indentation: the flank presses harder while the edge moves into the material
                fr += wgt * pd_coef * db * (vx * s + vy * c) / v_cut
            fx += -ft * c - fr * s
            fy += ft * s - fr * c
            fz += -fa
            power += ft * v_cut
            if h > chips[j]:
                chips[j] = h
    force[0] = fx
    force[1] = fy
    force[2] = fz
    force[3] = power


@jit
def feed_position(t, feed_v, ramp_t):
    """Nominal tool-centre position along x [m] at time ``t`` [s]; the feed velocity builds up
    linearly over ``ramp_t`` [s] (soft entry)."""
    if ramp_t <= 0.0:
        return feed_v * t
    if t <= 0.0:
        return 0.0
    if t < ramp_t:
        return 0.5 * feed_v * t * t / ramp_t
    return feed_v * (t - 0.5 * ramp_t)


@jit
def _relative(z, mdir, side, wp_offset, u, v, ut, uw):
    for i in range(3):
        u[i] = 0.0
        v[i] = 0.0
        ut[i] = 0.0
        uw[i] = 0.0
    for m in range(z.shape[0]):
        for i in range(3):
            d = mdir[m, i]
            if side[m] > 0:
                ut[i] += d * z[m, 0]
            else:
                uw[i] += d * z[m, 0]
            u[i] += side[m] * d * z[m, 0]
            v[i] += side[m] * d * z[m, 1]
    for i in range(3):
        # a quasi-static workpiece displacement (thermal expansion) held over the call
        if wp_offset[i] != 0.0:
            uw[i] += wp_offset[i]
            u[i] -= wp_offset[i]


@jit
def simulate_steps(
    n0, n1, dt, S, flute_offset, flute_radius, sinphi, cosphi, window, surf, db, coef,
    temp_c, temp_b, pd_coef, v_cut, feed_v, ramp_t,
    Phi, G0, G1, mdir, side,
    T0, heat_fraction, heat_capacity, conductance,
    z, state, wp_offset, energy,
    dexel_on, dexel_x0, dexel_dx, ymin, ymax, tipx, tipy,
    out_dt, out_force, out_tool, out_wp, out_chip, out_temp, out_idx,
    period_steps, once,
):
    """Advance the coupled cut from step ``n0`` to ``n1`` (method of steps, seed paper sec. 3.4-3.5).

    State that carries over between calls lives in the arrays ``z`` (modal displacement and
    velocity), ``state`` (temperature [degC], current force on the tool Fx, Fy, Fz [N], power [W],
    then the last output-channel values), ``surf``, ``ymin``/``ymax``/``tipx``/``tipy`` and
    ``out_idx``; a run is one call or many consecutive calls (progress reporting).

    Parameters
    ----------
    Phi, G0, G1 : float64[nm, 2, 2], float64[nm, 2], float64[nm, 2]
        Exact first-order-hold step of each mode: z1 = Phi z0 + G0 f0 + G1 f1 (Nigam & Jennings).
    mdir, side : float64[nm, 3], float64[nm]
        Mode directions; +1 for a tool mode, -1 for a workpiece mode.
    T0, heat_fraction, heat_capacity, conductance : float
        Preheat temperature [degC]; lumped heat balance C dT/dt = eta P - G (T - T0); a zero
        heat fraction keeps the temperature at ``state[0]``.
    wp_offset : float64[3]
        Quasi-static workpiece displacement at the cut point added to the modal one (thermal
        expansion), held over the call [m].
    energy : float64[1]
        Cutting energy: the integral of the cutting power Ft V is added to ``energy[0]`` [J].
    dexel_on : bool
        Keep the dexel walls: ``ymin``/``ymax`` [nz, nd] hold the lowest/highest y swept by an
        edge over each x dexel (spacing ``dexel_dx`` from ``dexel_x0``) [m].
    out_dt : float
        Output sample interval [s]; outputs are linear interpolations between steps.
    period_steps : int
        Steps per forcing period; ``once`` receives the relative displacement each period.

    Returns
    -------
    int
        ``OK`` or ``NON_FINITE`` (the state left the floating-point range).
    """
    nm = z.shape[0]
    nf = flute_offset.size
    nz = surf.shape[0]
    n_out = out_force.shape[0]
    law = temp_b > 0.0
    f0 = np.empty(nm)
    zp = np.empty((nm, 2))
    u = np.empty(3)
    v = np.empty(3)
    ut = np.empty(3)
    uw = np.empty(3)
    chips = np.empty(nf)
    force = np.empty(4)
    cur = np.empty(10 + nf)
    last = state[5:]

    T = state[0]
    if n0 == 0:
        _relative(z, mdir, side, wp_offset, u, v, ut, uw)
        factor = (temp_c * T) ** (-temp_b) if law else 1.0
        cut_forces(0, S, flute_offset, flute_radius, sinphi, cosphi, window, surf, db, coef,
                   factor, pd_coef, v_cut, feed_position(0.0, feed_v, ramp_t), u[0], u[1], v[0],
                   v[1], True, chips, force)
        for i in range(4):
            state[1 + i] = force[i]
        for j in range(nf):
            for k in range(nz):
                b = (flute_offset[j]) % S
                tipx[k, j] = feed_position(0.0, feed_v, ramp_t) + u[0] + flute_radius[j] * sinphi[k, b]
                tipy[k, j] = u[1] + flute_radius[j] * cosphi[k, b]
        for i in range(3):
            last[i] = -force[i]
            last[3 + i] = ut[i]
            last[6 + i] = uw[i]
        last[9] = T
        for j in range(nf):
            last[10 + j] = chips[j]
        if out_idx[0] == 0 and n_out > 0:
            for i in range(3):
                out_force[0, i] = last[i]
                out_tool[0, i] = last[3 + i]
                out_wp[0, i] = last[6 + i]
            out_temp[0] = T
            for j in range(nf):
                out_chip[0, j] = chips[j]
            out_idx[0] = 1
        for i in range(3):
            once[0, i] = u[i]

    for n in range(n0, n1):
        t1 = (n + 1) * dt
        fx = state[1]
        fy = state[2]
        fz = state[3]
        p0 = state[4]
        # predictor: zero-order hold on the force at the start of the step
        for m in range(nm):
            f0[m] = side[m] * (mdir[m, 0] * fx + mdir[m, 1] * fy + mdir[m, 2] * fz)
            for r in range(2):
                zp[m, r] = (Phi[m, r, 0] * z[m, 0] + Phi[m, r, 1] * z[m, 1]
                            + (G0[m, r] + G1[m, r]) * f0[m])
        _relative(zp, mdir, side, wp_offset, u, v, ut, uw)
        factor = (temp_c * T) ** (-temp_b) if law else 1.0
        cx1 = feed_position(t1, feed_v, ramp_t)
        cut_forces(n + 1, S, flute_offset, flute_radius, sinphi, cosphi, window, surf, db, coef,
                   factor, pd_coef, v_cut, cx1, u[0], u[1], v[0], v[1], False, chips, force)
        # corrector: first-order hold between the start force and the predicted end force
        for m in range(nm):
            f1 = side[m] * (mdir[m, 0] * force[0] + mdir[m, 1] * force[1] + mdir[m, 2] * force[2])
            z0 = z[m, 0]
            z1 = z[m, 1]
            for r in range(2):
                zp[m, r] = Phi[m, r, 0] * z0 + Phi[m, r, 1] * z1 + G0[m, r] * f0[m] + G1[m, r] * f1
            z[m, 0] = zp[m, 0]
            z[m, 1] = zp[m, 1]
        _relative(z, mdir, side, wp_offset, u, v, ut, uw)
        cut_forces(n + 1, S, flute_offset, flute_radius, sinphi, cosphi, window, surf, db, coef,
                   factor, pd_coef, v_cut, cx1, u[0], u[1], v[0], v[1], True, chips, force)
        if not (math.isfinite(force[0]) and math.isfinite(force[1]) and math.isfinite(u[0])):
            return NON_FINITE
        for i in range(4):
            state[1 + i] = force[i]
        energy[0] += 0.5 * (p0 + force[3]) * dt

        # lumped heat balance, exact for the mean power over the step
        if heat_fraction > 0.0:
            q = heat_fraction * 0.5 * (p0 + force[3])
            if conductance > 0.0:
                a = math.exp(-conductance * dt / heat_capacity)
                T = T0 + (T - T0) * a + q / conductance * (1.0 - a)
            else:
                T += q * dt / heat_capacity
            state[0] = T

        if dexel_on:
            nd = ymin.shape[1]
            for j in range(nf):
                b = (n + 1 + flute_offset[j]) % S
                rj = flute_radius[j]
                for k in range(nz):
                    xe = cx1 + u[0] + rj * sinphi[k, b]
                    ye = u[1] + rj * cosphi[k, b]
                    xs = tipx[k, j]
                    ys = tipy[k, j]
                    tipx[k, j] = xe
                    tipy[k, j] = ye
                    # only the edge sweeping past phi = 0 or pi generates a wall
                    if abs(cosphi[k, b]) < 0.95 or xe == xs:
                        continue
                    a0 = (min(xs, xe) - dexel_x0) / dexel_dx
                    a1 = (max(xs, xe) - dexel_x0) / dexel_dx
                    # clamp in floating point: a diverging edge path (huge or not finite) has
                    # no integer index, and it sweeps no dexel
                    if not (a1 >= 0.0 and a0 <= nd - 1.0):
                        continue
                    i0 = int(math.ceil(max(a0, 0.0)))
                    i1 = int(math.floor(min(a1, nd - 1.0)))
                    for i in range(i0, i1 + 1):
                        xi = dexel_x0 + i * dexel_dx
                        y = ys + (xi - xs) / (xe - xs) * (ye - ys)
                        if y < ymin[k, i]:
                            ymin[k, i] = y
                        if y > ymax[k, i]:
                            ymax[k, i] = y

        if (n + 1) % period_steps == 0:
            p = (n + 1) // period_steps
            if p < once.shape[0]:
                for i in range(3):
                    once[p, i] = u[i]

        for i in range(3):
            cur[i] = -force[i]
            cur[3 + i] = ut[i]
            cur[6 + i] = uw[i]
        cur[9] = T
        for j in range(nf):
            cur[10 + j] = chips[j]
        k_out = out_idx[0]
        while k_out < n_out and k_out * out_dt <= t1 * (1.0 + 1e-14):
            w = (k_out * out_dt - n * dt) / dt
            w = min(max(w, 0.0), 1.0)
            for i in range(3):
                out_force[k_out, i] = last[i] + w * (cur[i] - last[i])
                out_tool[k_out, i] = last[3 + i] + w * (cur[3 + i] - last[3 + i])
                out_wp[k_out, i] = last[6 + i] + w * (cur[6 + i] - last[6 + i])
            out_temp[k_out] = last[9] + w * (cur[9] - last[9])
            for j in range(nf):
                out_chip[k_out, j] = last[10 + j] + w * (cur[10 + j] - last[10 + j])
            k_out += 1
        out_idx[0] = k_out
        for i in range(10 + nf):
            last[i] = cur[i]
    return OK
