"""The diagnosis report (``millstab.diagnosis/1``, ``docs/spec/cli.md``).

:func:`diagnose` compares every cut of a campaign with the nominal model, locates the residual
structure, fits the candidate effects of :mod:`.effects`, selects among them (:mod:`.select`),
and reports the located mismatches, every hypothesis with its change of BIC and cross-validated
gain, the selected effects, label accuracy and force error before and after, and the corrected
model. Optional fields beyond the wire format's (cli.md allows them): per-hypothesis ``step``,
``selected`` and ``seed``; per-finding ``kind`` and ``significant``; ``models`` per workpiece
variant; ``cuts`` (each cut's limits before and after); ``boundaries`` (lobes before and after per
operating condition, for the chart); ``notes``.
"""

from __future__ import annotations

import os
from typing import Any, BinaryIO, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .. import spec
from ..dynamics.build import assemble_system
from ..errors import InvalidInputError
from ..io.campaign import CampaignData, read_campaign
from ..stability import compute_lobes
from .effects import candidates
from .likelihood import (
    LABEL_MARGIN,
    Data,
    ModelState,
    Predictor,
    force_nrmse,
    harmonic_nrmse,
    label_accuracy,
    negative_log_likelihood,
)
from .locate import locate
from .observations import observe
from .select import (
    BIC_EVIDENCE,
    MIN_CV_GAIN,
    FittedCandidate,
    bic,
    cross_validated_gain,
    fit_candidate,
    profile_interval,
)

DIAGNOSIS_FORMAT = "millstab.diagnosis/1"
#: vocabulary of effects (cli.md); the library fits those it has a model for
EFFECTS = ("none", "workpiece_mode", "temperature_softening", "process_damping", "runout", "sensor_dynamics",
           "edge_forces", "cross_coupling")
#: at most this many effects are selected one after the other
MAX_EFFECTS = 3
#: largest depth searched: this multiple of the deepest cut, at least MIN_DEPTH [m]
DEPTH_FACTOR = 4.0
MIN_DEPTH = 10e-3
#: speeds of a chart boundary; operating conditions given a boundary (most cuts first)
CHART_SPEEDS = 201
CHART_CONDITIONS = 6


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class WhereEntry(_Model):
    what: str = Field(description="The mismatch, in words, with the covariates it lies on.")
    cuts: list[str] = Field(description="Ids of the cuts that show it.")
    kind: Literal["label", "frequency", "force", "spectrum"] | None = None
    significant: bool = Field(True, description="Whether it stands out of the noise of the other cuts.")


class Hypothesis(_Model):
    effect: str = Field(description="Effect name (cli.md vocabulary).")
    parameters: dict[str, Any] = Field(description="Fitted parameters, unit-suffixed.")
    delta_bic: float = Field(description="BIC of the model with the effect minus BIC of the model it extends.")
    cross_validated_gain: float | None = Field(
        description="Held-out log-likelihood gain per held-out observation over the model it extends [nats]."
    )
    step: int = Field(1, description="Round of the forward selection it was fitted in.")
    selected: bool = False
    seed: str = Field("", description="What the fit was seeded from.")


class Metrics(_Model):
    label_accuracy: float | None = Field(description="Fraction of labelled cuts predicted right [-].")
    force_nrmse: float | None = Field(description="RMS mean-force residual over RMS mean force [-].")
    harmonic_nrmse: float | None = Field(
        None, description="RMS residual of the spindle harmonics between the tooth harmonics over the RMS "
        "tooth-harmonic amplitude [-] (multi-flute cutters with force signals)."
    )
    negative_log_likelihood: float = Field(description="Of every observation [nats].")
    label_accuracy_held_out: float | None = Field(
        None, description="Fraction of labelled cuts predicted right by the model fitted without them "
        "(cross-validation folds of the selected effect; the baseline's own prediction where no effect "
        "is selected) [-]. Recorded-signal campaigns only."
    )


class FitSection(_Model):
    before: Metrics
    after: Metrics


class ModelSection(_Model):
    system: spec.System
    operation: spec.Operation


class VariantModel(_Model):
    workpiece: str
    system: spec.System


class CutDiagnosis(_Model):
    id: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    workpiece: str
    workpiece_temperature_degc: float
    label: Literal["stable", "chatter"] | None = Field(
        description="Observed label (classified signals, else recorded)."
    )
    chatter_frequency_hz: float | None
    limit_before_mm: float | None = Field(
        description="Nominal limit at the cut [mm]; null: none up to the search depth."
    )
    limit_after_mm: float | None
    predicted_before: Literal["stable", "chatter"]
    predicted_after: Literal["stable", "chatter"]
    simulated_frequency_before_hz: float | None = Field(
        None, description="Frequency of the largest component off the forced harmonics in the "
        "simulation of the cut with the calibrated model, as its chatter frequency is read from a "
        "recording [Hz] (time-domain diagnosis; null where there is none).")
    simulated_frequency_after_hz: float | None = Field(
        None, description="The same with the selected effects [Hz].")


class BoundarySection(_Model):
    workpiece: str
    radial_depth_mm: float
    milling: Literal["down", "up"]
    workpiece_temperature_degc: float
    cuts: list[str]
    before: spec.LobeResult
    after: spec.LobeResult


class UntestedEffect(_Model):
    effect: str = Field(description="Effect name (cli.md vocabulary).")
    reason: str = Field(description="Why the campaign cannot test it.")


class DiagnosisReport(_Model):
    """A diagnosis report (``millstab.diagnosis/1``)."""

    format: Literal["millstab.diagnosis/1"] = DIAGNOSIS_FORMAT
    mismatch_found: bool
    where: list[WhereEntry]
    hypotheses: list[Hypothesis]
    selected: list[str]
    fit: FitSection
    model: ModelSection
    models: list[VariantModel] = Field(default_factory=list, description="Corrected system per workpiece variant.")
    cuts: list[CutDiagnosis] = Field(default_factory=list)
    boundaries: list[BoundarySection] = Field(default_factory=list)
    method: str = Field("zoa", description="Stability method of the predictions.")
    label_margin: float = Field(LABEL_MARGIN, description="Label margin s of P(chatter) = logistic(ln(a/a_lim)/s) [-].")
    untested: list[UntestedEffect] = Field(
        default_factory=list, description="Effects the campaign holds no data to test, and why.")
    notes: list[str] = Field(default_factory=list)
    provenance: spec.Provenance | None = Field(None, description="Set by the web service and the CLI.")


def diagnose(
    campaign: CampaignData | str | os.PathLike | bytes | BinaryIO,
    progress: Callable[[float], None] | None = None,
    margin: float = LABEL_MARGIN,
    method: str = "zoa",
    workers: int = 1,
    mapper=None,
) -> DiagnosisReport:
    """Diagnose a campaign: where the nominal model misses, which effect explains it, fitted.

    Parameters
    ----------
    campaign : CampaignData, path, zip bytes or binary file
        A loaded campaign or anything :func:`~solver.io.read_campaign` reads.
    progress : callable, optional
        Called with the fraction done in [0, 1]; may raise :class:`~solver.errors.Cancelled`.
    margin : float
        Label margin s (relative depth) [-].
    method : str
        Stability method of the predictions of a campaign without force signals (``zoa``:
        milliseconds per boundary).
    workers : int
        Processes that simulate cuts in parallel (campaigns with force signals).
    mapper : callable, optional
        ``mapper(tasks) -> features``: simulates the cuts instead of that pool (a job worker
        spreads them over the idle workers); see :class:`~.simulated.Simulator`.

    Returns
    -------
    DiagnosisReport
    """
    if not (np.isfinite(margin) and 0 < margin <= 2):
        raise InvalidInputError("margin", margin, "a relative depth in (0, 2]")
    tick = progress or (lambda f: None)
    tick(0.0)
    data = campaign if isinstance(campaign, CampaignData) else read_campaign(campaign)
    c = data.campaign
    if c.model is None:
        raise InvalidInputError("model", None, "a nominal model (system + operation) to diagnose against")
    if any(cut.id in data.recordings for cut in c.cuts):
        # recordings: every cut is simulated in the time domain and compared feature by feature
        from .discover import diagnose_recorded

        return diagnose_recorded(data, progress, workers, mapper)
    notes: list[str] = ["no force signals: labels and chatter frequencies are compared with the "
                        f"{method} stability limits of the model (a label margin s = {margin:g})"]
    obs = observe(data, notes)
    arrays = Data.of(obs, c.model.system.tool.flutes)
    informative = (arrays.y >= 0) | np.all(np.isfinite(arrays.force[:, :2]), axis=1)
    if not np.any(informative):
        raise InvalidInputError("cuts", len(c.cuts), "at least one cut with a label or force signals")
    tick(0.1)
    max_depth = max(MIN_DEPTH, DEPTH_FACTOR * max(o.depth for o in obs))
    predictor = Predictor(obs, max_depth, method)
    nominal = ModelState(c.model.system.model_dump(mode="json"))
    t_nom = c.model.operation.workpiece_temperature_degc
    temps = sorted({o.operation.workpiece_temperature_degc for o in obs})
    t_ref = t_nom if t_nom > 0 else next((t for t in temps if t > 0), 25.0)
    sys_nom = c.model.system
    mode_freqs = np.array([m.frequency_hz for m in sys_nom.machine.modes]
                          + [m.frequency_hz for m in (sys_nom.workpiece.modes if sys_nom.workpiece else [])])

    pred0 = predictor.predict(nominal)
    fit0 = negative_log_likelihood(pred0, arrays, margin=margin)
    findings = locate(obs, pred0, arrays, mode_freqs)
    n_obs = fit0.observations
    tick(0.2)

    current, cur_nll, done = nominal, fit0.nll, set()
    hypotheses: list[Hypothesis] = []
    selected: list[str] = []
    for step in range(1, MAX_EFFECTS + 1):
        cands = candidates(obs, arrays, findings, current, t_ref, done, notes if step == 1 else [])
        best: dict[str, FittedCandidate] = {}
        for j, cand in enumerate(cands):
            theta, nll = fit_candidate(cand, current, predictor, arrays, margin=margin)
            d = bic(nll, cand.penalised_params, n_obs) - bic(cur_nll, 0, n_obs)
            if cand.effect not in best or nll < best[cand.effect].nll:
                best[cand.effect] = FittedCandidate(cand, theta, cand.apply(current, theta), nll, d)
            tick(0.2 + 0.6 * ((step - 1) + 0.5 * (j + 1) / max(len(cands), 1)) / MAX_EFFECTS)
        scored = []
        for j, fc in enumerate(best.values()):
            cv = cross_validated_gain(fc.candidate, fc.theta, current, predictor, arrays, margin)
            scored.append(FittedCandidate(fc.candidate, fc.theta, fc.state, fc.nll, fc.delta_bic, cv))
            tick(0.2 + 0.6 * ((step - 1) + 0.5 + 0.5 * (j + 1) / max(len(best), 1)) / MAX_EFFECTS)
        ok = [s for s in scored if s.delta_bic < -BIC_EVIDENCE and s.cv_gain is not None and s.cv_gain > MIN_CV_GAIN]
        choice = min(ok, key=lambda s: s.delta_bic) if ok else None
        for s in sorted(scored, key=lambda s: s.delta_bic):
            params = s.candidate.parameters(s.theta)
            if s is choice and s.candidate.n_params == 1:
                lo, hi = profile_interval(s.candidate, current, predictor, arrays, s.theta, s.nll, margin)
                params["interval_95"] = [lo, hi]
            hypotheses.append(Hypothesis(
                effect=s.candidate.effect, parameters=params,
                delta_bic=float(s.delta_bic), cross_validated_gain=s.cv_gain, step=step,
                selected=s is choice, seed=s.candidate.seed,
            ))
        if choice is None:
            break
        selected.append(choice.candidate.effect)
        done.add(choice.candidate.effect)
        current, cur_nll = choice.state, choice.nll
    tick(0.85)

    pred1 = predictor.predict(current)
    fit1 = negative_log_likelihood(pred1, arrays, margin=margin)
    where = [WhereEntry(what=f.what, cuts=list(f.cuts), kind=f.kind, significant=f.significant) for f in findings]
    variants = sorted({o.variant for o in obs})
    models = [VariantModel(workpiece=v, system=spec.System.model_validate(current.system_doc(v)))
              for v in variants if current.variant_modes.get(v)]
    main = _main_system(current, obs)
    report = DiagnosisReport(
        mismatch_found=bool(selected) or any(w.significant for w in where),
        where=where,
        hypotheses=hypotheses,
        selected=selected or ["none"],
        fit=FitSection(before=_metrics(pred0, arrays, fit0.nll), after=_metrics(pred1, arrays, fit1.nll)),
        model=ModelSection(system=main, operation=c.model.operation),
        models=models,
        cuts=[_cut_row(o, c.cuts[o.index], arrays, i, pred0, pred1, max_depth) for i, o in enumerate(obs)],
        boundaries=_boundaries(obs, nominal, current, max_depth, notes),
        method=method, label_margin=margin, notes=notes,
    )
    tick(1.0)
    return report


def _metrics(pred, arrays, nll) -> Metrics:
    return Metrics(label_accuracy=label_accuracy(pred, arrays), force_nrmse=force_nrmse(pred, arrays),
                   harmonic_nrmse=harmonic_nrmse(pred, arrays), negative_log_likelihood=float(nll))


def _main_system(state: ModelState, obs) -> spec.System:
    """The corrected system of the variant with most cuts among those given modes of their own."""
    counts: dict[str, int] = {}
    for o in obs:
        if state.variant_modes.get(o.variant):
            counts[o.variant] = counts.get(o.variant, 0) + 1
    doc = state.system_doc(max(counts, key=counts.get)) if counts else state.system
    return spec.System.model_validate(doc)


def _lim(v: float, max_depth: float) -> float | None:
    return None if not np.isfinite(v) or v >= max_depth * (1 - 1e-12) else float(v * 1e3)


def _cut_row(o, cut, arrays, i, pred0, pred1, max_depth) -> CutDiagnosis:
    # the cut's speed and depth as the campaign gives them, not through SI and back
    return CutDiagnosis(
        id=o.id, spindle_speed_rpm=cut.spindle_speed_rpm, axial_depth_mm=cut.axial_depth_mm, workpiece=o.variant,
        workpiece_temperature_degc=o.operation.workpiece_temperature_degc, label=o.label,
        chatter_frequency_hz=float(arrays.freq[i]) if np.isfinite(arrays.freq[i]) else None,
        limit_before_mm=_lim(pred0.limit[i], max_depth), limit_after_mm=_lim(pred1.limit[i], max_depth),
        predicted_before="chatter" if o.depth >= pred0.limit[i] else "stable",
        predicted_after="chatter" if o.depth >= pred1.limit[i] else "stable",
    )


def _boundaries(obs, before: ModelState, after: ModelState, max_depth: float,
                notes: list[str]) -> list[BoundarySection]:
    groups: dict[tuple, list] = {}
    for o in obs:
        groups.setdefault(o.condition, []).append(o)
    rpm = np.array([o.rpm for o in obs])
    lo, hi = float(rpm.min()), float(rpm.max())
    if hi < 1.02 * lo:
        lo, hi = 0.95 * lo, 1.05 * hi
    out = []
    for (variant, ae, milling, temp), items in sorted(groups.items(), key=lambda kv: -len(kv[1]))[:CHART_CONDITIONS]:
        speeds = np.unique(np.concatenate([np.linspace(lo, hi, CHART_SPEEDS), [o.rpm for o in items]]))
        op = items[0].operation
        res = []
        for state in (before, after):
            try:
                si = assemble_system(spec.system_to_si(spec.System.model_validate(state.system_doc(variant)), op))
                lobes = spec.lobe_result_from(compute_lobes(si, speeds * 2 * np.pi / 60, max_depth, "zoa"))
                # the boundary is what the chart and a reader need; the individual lobes would
                # make the report megabytes long
                res.append(lobes.model_copy(update={"lobes": None}))
            except (InvalidInputError, ValueError) as exc:
                notes.append(f"boundaries: none at {variant}, {temp:g} degC ({exc})")
                break
        if len(res) == 2:
            out.append(BoundarySection(workpiece=variant, radial_depth_mm=ae, milling=milling,
                                       workpiece_temperature_degc=temp, cuts=[o.id for o in items],
                                       before=res[0], after=res[1]))
    return out


def solve_diagnosis(campaign, progress: Callable[[float], None] | None = None) -> DiagnosisReport:
    """Run a diagnosis on a campaign (loaded data, a folder, a zip path or zip bytes)."""
    return diagnose(campaign, progress)


__all__ = ["DIAGNOSIS_FORMAT", "EFFECTS", "DiagnosisReport", "diagnose", "solve_diagnosis"]
