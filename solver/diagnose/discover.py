"""Mismatch discovery on recorded campaigns: calibrate, simulate every cut, fit each effect,
select by the BIC over cuts and the held-out gain (:mod:`.simulated`, :mod:`.hypotheses`)."""

from __future__ import annotations

import logging
import math
from typing import Callable

import numpy as np

from .. import spec
from ..identify.baseline import remove_baselines
from ..io.campaign import CampaignData
from . import hypotheses as H
from .simulated import (
    BIC_EVIDENCE,
    EARLY_WARMUP,
    INCONCLUSIVE_BIC,
    WARMUP_S,
    WARMUP_TEETH,
    Simulator,
    best_window,
    calibrate,
    force_scatter,
    frequency_residual,
    harmonic_chi2,
    observe_cases,
    profile_coefficients,
    window,
    window_logliks,
)

log = logging.getLogger(__name__)


def _band(rpm: float, split: float) -> str:
    return "low" if rpm < split else "high"


def _span(ids: list[str]) -> str:
    return ", ".join(ids) if len(ids) <= 4 else f"{ids[0]}-{ids[-1]} ({len(ids)} cuts)"


def diagnose_recorded(data: CampaignData, progress: Callable[[float], None] | None = None,
                      workers: int = 1, mapper=None):
    """Diagnosis report of a campaign whose cuts carry force signals (``millstab.diagnosis/1``);
    ``workers`` and ``mapper``: how its cuts are simulated (see :class:`.simulated.Simulator`)."""
    from .report import EFFECTS, CutDiagnosis, DiagnosisReport, FitSection, Hypothesis, Metrics, ModelSection, \
        UntestedEffect, VariantModel

    tick = progress or (lambda f: None)
    notes: list[str] = []
    data = remove_baselines(data, notes)
    c = data.campaign
    cases, spindle_forced = observe_cases(data, notes)
    t_nom = c.model.operation.workpiece_temperature_degc
    temps = sorted({k.temperature for k in cases})
    t_ref = t_nom if t_nom in temps or not temps else min(temps, key=lambda t: abs(t - t_nom))
    base, ff, frf_angles = calibrate(data, cases, t_ref, notes)
    have_frfs = any(f.location == "tool" and f.id in data.frfs for f in c.frfs)
    nominal_modes = c.model.system.model_dump(mode="json")["machine"]["modes"]
    tick(0.05)
    flutes = c.model.system.tool.flutes
    with Simulator(cases, flutes, spindle_forced, workers, mapper) as sim:
        all_idx = list(range(len(cases)))
        sims0 = sim.run(base, all_idx)
        base, sims0 = profile_coefficients(sim, cases, base, sims0, ff, flutes, t_ref, notes)
        K = np.array([base.system["cutting"]["kt_n_per_mm2"] * 1e6, base.system["cutting"]["kr_n_per_mm2"] * 1e6,
                      base.system["cutting"]["kte_n_per_mm"] * 1e3, base.system["cutting"]["kre_n_per_mm"] * 1e3])
        tick(0.2)
        scatter, n_ref = force_scatter(cases, sims0, t_ref)
        notes.append(f"mean-force scatter of a channel between recordings and the calibrated simulation: "
                     f"{scatter.force:.2f} N + 2 % (robust, over {n_ref} stable reference cuts)"
                     + (f"; {scatter.force_unzeroed:.2f} N + 2 % on the recordings that keep their amplifier's "
                        "offset" if scatter.force_unzeroed is not None else ""))
        ll0w = window_logliks(cases, sims0, scatter, flutes, all_idx)
        w0 = best_window(ll0w)
        ll0 = ll0w[w0]
        notes.append(warmup_note(ll0w, w0))
        # the baseline's cuts as read at its warm-up: what steers the searches and is reported
        # (every candidate is then read at the warm-up that suits it best, Context.evaluate)
        sims0 = {i: window(s, w0) for i, s in sims0.items()}
        ctx = H.Context(cases, sim, base, ll0, sims0, scatter, flutes, t_ref, c.model.system.tool, K, ff, ll0w)
        n = len(cases)

        outcomes: list[H.Outcome] = []
        analytic = [H.temperature_softening, H.edge_forces, H.runout, H.sensor_dynamics]
        fits = {}
        for j, fn in enumerate(analytic):
            o, fit, pool, affected = fn(ctx, notes)
            if o is not None:
                if len(affected) < len(cases):
                    o.n_cuts = len(affected)
                outcomes.append(o)
                fits[o.effect] = (fit, pool, affected)
            tick(0.2 + 0.1 * (j + 1))
        for o in H.workpiece_modes(ctx, notes):
            outcomes.append(o)
        tick(0.6)
        for fn in (H.process_damping, lambda ctx, notes: H.cross_coupling(ctx, notes, frf_angles, have_frfs, nominal_modes)):
            o = fn(ctx, notes)
            if o is not None:
                outcomes.append(o)
        tick(0.8)
        for o in outcomes:
            # the penalty's sample size is the number of cuts the parameters are estimated from
            # (Raftery 1995, the effective sample size of BIC): a fixture's mode is fitted on
            # that fixture's cuts alone
            o.delta_bic = float(-2.0 * (np.sum(o.ll - ll0) + o.extra_gain)
                                + o.n_params * math.log(max((o.n_cuts or n) + o.n_extra, 2)))
            if o.delta_bic < -BIC_EVIDENCE and o.cv_ll is None and o.effect in fits:
                fit, pool, affected = fits[o.effect]
                o.cv_ll, o.cv_labels = H.analytic_cv(ctx, fit, pool, affected)
            if o.cv_ll is not None:
                o.cv_gain = float((np.sum(o.cv_ll - ll0) + o.extra_cv_gain) / (len(ll0) + o.n_extra))
        tick(0.9)
        # one hypothesis per effect: the best workpiece variant
        best: dict[str, H.Outcome] = {}
        for o in outcomes:
            if o.effect not in best or o.delta_bic < best[o.effect].delta_bic:
                best[o.effect] = o
        ranked = sorted(best.values(), key=lambda o: o.delta_bic)
        ok = [o for o in ranked if o.delta_bic < -BIC_EVIDENCE and o.cv_gain is not None and o.cv_gain > 0]
        choice = ok[0] if ok else None
        if choice is not None and len(ok) > 1 and ok[1].delta_bic - choice.delta_bic < INCONCLUSIVE_BIC:
            other = ok[1]
            diff = np.abs(choice.ll - other.ll)
            k = int(np.argmax(diff))
            notes.append(f"inconclusive between {choice.effect} and {other.effect} (BIC {choice.delta_bic:.1f} "
                         f"against {other.delta_bic:.1f}); cut {cases[k].id} "
                         f"({cases[k].rpm:g} rpm, {cases[k].depth * 1e3:g} mm, {cases[k].variant}) tells them "
                         "apart most, a repeat or a deeper cut there would decide")
        if choice is None:
            note = undecided_note(ranked, ll0, cases)
            if note is not None:
                notes.append(note)
        final = choice.state if choice is not None else base
        if choice is None:
            held_labels = ctx.labels(sims0)
        elif choice.cv_labels is None and choice.effect in fits:
            _, held_labels = H.analytic_cv(ctx, *fits[choice.effect])
        else:
            held_labels = choice.cv_labels
        sims1 = sim.run(final, all_idx)
    ll1w = window_logliks(cases, sims1, scatter, flutes, all_idx)
    w1 = best_window(ll1w)
    ll1 = ll1w[w1]
    sims1 = {i: window(s, w1) for i, s in sims1.items()}

    def metrics(sims, ll, held=None):
        lab = [(cases[i].label, sims[i].label) for i in all_idx if cases[i].label and sims[i] is not None]
        acc = float(np.mean([a == b for a, b in lab])) if lab else None
        lab_held = [(cases[i].label, held[i]) for i in all_idx if cases[i].label and i in (held or {})]
        acc_held = float(np.mean([a == b for a, b in lab_held])) if lab_held else None
        rs, fs = [], []
        for i in all_idx:
            s, cf = sims[i], cases[i].features
            if s is None or cf is None or cf.chatter or s.chatter:
                continue
            rs.append(cf.mean_force - s.mean_force)
            fs.append(cf.mean_force)
        nrmse = float(np.sqrt(np.mean(np.square(rs))) / np.sqrt(np.mean(np.square(fs)))) if rs else None
        return Metrics(label_accuracy=acc, force_nrmse=nrmse, negative_log_likelihood=float(-np.sum(ll)),
                       label_accuracy_held_out=acc_held)

    hyps = []
    for o in ranked:
        hyps.append(Hypothesis(effect=o.effect, parameters=o.parameters, delta_bic=o.delta_bic,
                               cross_validated_gain=o.cv_gain, step=1, selected=o is choice, seed=o.seed))
    where = _where(cases, sims0, scatter, flutes)
    main = spec.System.model_validate(final.system)
    models = [VariantModel(workpiece=v, system=spec.System.model_validate(final.system_doc(v)))
              for v in sorted(final.variant_modes)]
    rows = []
    for i in all_idx:
        k, cut = cases[i], c.cuts[cases[i].index]  # speed and depth as the campaign gives them
        rows.append(CutDiagnosis(
            id=k.id, spindle_speed_rpm=cut.spindle_speed_rpm, axial_depth_mm=cut.axial_depth_mm, workpiece=k.variant,
            workpiece_temperature_degc=k.temperature, label=k.label,
            chatter_frequency_hz=float(k.chatter_freq) if np.isfinite(k.chatter_freq) else None,
            limit_before_mm=None, limit_after_mm=None,
            predicted_before=sims0[i].label if sims0[i] is not None else "chatter",
            predicted_after=sims1[i].label if sims1[i] is not None else "chatter",
            simulated_frequency_before_hz=_peak(sims0[i]), simulated_frequency_after_hz=_peak(sims1[i])))
    notes.append(f"{sim.simulations} time-domain cut simulations")
    untested = []
    for note in notes:
        head, _, rest = note.partition(": not tested (")
        if rest and head in EFFECTS:
            untested.append(UntestedEffect(effect=head, reason=rest.rstrip(")")))
    return DiagnosisReport(
        mismatch_found=choice is not None,
        where=where, hypotheses=hyps, selected=[choice.effect] if choice is not None else ["none"],
        fit=FitSection(before=metrics(sims0, ll0, {i: (s.label if s is not None else "chatter")
                                                     for i, s in sims0.items()}),
                       after=metrics(sims1, ll1, held_labels)),
        model=ModelSection(system=main, operation=c.model.operation), models=models, cuts=rows,
        boundaries=[], method="time-domain", untested=untested, notes=notes)


def warmup_note(lls: np.ndarray, w: int) -> str:
    """What the notes say of the warm-up the recordings are matched at (``lls`` by warm-up)."""
    fractions = list(EARLY_WARMUP) + [1.0]
    tot = lls.sum(axis=1)
    others = ", ".join(f"{f:g}: {v - tot[w]:+.1f}" for f, v in zip(fractions, tot) if f != fractions[w])
    return (f"how long each cut had run before its record is not in the campaign: the calibrated simulation "
            f"matches the recordings best read after {fractions[w]:g} of the warm-up (of {WARMUP_S:g} s and "
            f"at least {WARMUP_TEETH} tooth periods); log-likelihood at the other fractions against it: {others}")


def undecided_note(ranked: list, ll0: np.ndarray, cases: list) -> str | None:
    """What the notes say when no effect is selected but one points a way (``ranked`` by delta
    BIC): improving the cuts with a positive held-out gain but short of the BIC's bar, "evidence
    too thin"; past the bar but without a positive held-out gain (a cut or two carry it, and a fit
    without them does not find it), "not confirmed"; each naming the cut that carries most of it.
    None when nothing points a way."""
    weak = [o for o in ranked if -BIC_EVIDENCE <= o.delta_bic < 0 and o.cv_gain is not None and o.cv_gain > 0]
    unconfirmed = [o for o in ranked if o.delta_bic < -BIC_EVIDENCE and o.cv_gain is not None and o.cv_gain <= 0]
    if weak:
        o = weak[0]
        head = (f"evidence too thin: {o.effect} ({o.seed}) improves the cuts (BIC {o.delta_bic:.1f}, "
                f"held-out gain {o.cv_gain:.3f}) but not beyond {-BIC_EVIDENCE:g}")
    elif unconfirmed:
        o = unconfirmed[0]
        head = (f"not confirmed: {o.effect} ({o.seed}) lowers the BIC by {-o.delta_bic:.1f} but does not "
                f"predict held-out cuts (gain {o.cv_gain:.3f})")
    else:
        return None
    k = int(np.argmax(np.asarray(o.ll) - ll0))
    c = cases[k]
    return (f"{head}; cut {c.id} ({c.rpm:g} rpm, {c.depth * 1e3:g} mm, {c.variant}) carries most of it, "
            "a repeat there and cuts between its ladder neighbours would decide")


def _peak(sim) -> float | None:
    return float(sim.peak_freq) if sim is not None and np.isfinite(sim.peak_freq) else None


def _where(cases, sims0, scatter, flutes):
    from .report import WhereEntry

    rpms = sorted({k.rpm for k in cases})
    split = math.sqrt(rpms[0] * rpms[-1]) if rpms else 0.0
    groups: dict[tuple, list[str]] = {}
    for i, k in enumerate(cases):
        s = sims0[i]
        if s is None:
            continue
        key = (k.variant, k.temperature, _band(k.rpm, split))
        if k.label is not None and s.label != k.label:
            groups.setdefault(("label",) + key, []).append(k.id)
        elif k.label == "chatter" and s.chatter and \
                frequency_residual(k.chatter_freq, s.chatter_freq, flutes * k.spindle_freq) > 0.06:
            groups.setdefault(("frequency",) + key, []).append(k.id)
        elif k.features is not None and not k.features.chatter and not s.chatter:
            sig = scatter.mean_force_sigma(k, s.mean_force)
            if np.mean(((k.features.mean_force - s.mean_force) / sig) ** 2) > 9:
                groups.setdefault(("force",) + key, []).append(k.id)
            if harmonic_chi2(k, s, flutes) > 9:
                groups.setdefault(("spectrum",) + key, []).append(k.id)
    text = {"label": "labels differ from the calibrated simulation",
            "frequency": "chatter frequencies differ from the calibrated simulation",
            "force": "mean forces differ from the calibrated simulation beyond their scatter",
            "spectrum": "force harmonics differ from the calibrated simulation beyond noise"}
    out = []
    for (kind, v, t, band), ids in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        out.append(WhereEntry(what=f"{text[kind]} on {_span(ids)} ({v}, {t:g} degC, {band} speed band)",
                              cuts=ids, kind=kind, significant=len(ids) >= 2))
    return out
