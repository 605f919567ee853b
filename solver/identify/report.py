"""The identification report (``millstab.identification/1``, ``docs/spec/cli.md``): machine
modes from the FRFs, cutting coefficients (and temperature law) from stable cuts, classification of
every recorded cut against its label, and the stability boundary the identified model predicts
over the campaign's speeds, with each cut's predicted label against its observed one.

The prediction is an extension of the wire format (``predicted_stability``, ``nominal_stability``;
cli.md allows added optional fields): the identified model is the nominal one with every part the
campaign identified put in its place (tool-point modes, cutting coefficients, temperature law).
"""

from __future__ import annotations

import math
import os
from typing import Annotated, BinaryIO, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .. import spec
from ..dynamics.build import assemble_system
from ..errors import InvalidInputError
from ..io.campaign import CampaignData, read_campaign
from ..io.models import Campaign
from ..dynamics.modal_fit import fit_modes
from .baseline import remove_baselines
from .calibrate import calibrate_campaign
from .classify import agreement
from .joints import JointsSection, identify_campaign_joints
from .coefficients import (
    COEFFICIENTS,
    MeanForceSample,
    fit_temperature_law,
    mean_force_design,
)

REPORT_FORMAT = "millstab.identification/1"
#: speeds of a predicted boundary, evenly spread over the campaign's range (cut speeds are added)
PREDICTION_SPEEDS = 201
#: largest depth searched: this multiple of the deepest cut, and at least PREDICTION_MIN_DEPTH [mm]
PREDICTION_DEPTH_FACTOR = 4.0
PREDICTION_MIN_DEPTH = 10.0
#: operating conditions (immersion, milling, temperature) with a boundary of their own, most cuts first
MAX_CONDITIONS = 4


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FittedMode(spec.Mode):
    """A mode in system-spec form with the fit error of its band."""

    fit_error: Annotated[float, Field(ge=0)] = Field(
        description="Relative RMS residual of the fit in the mode's band (fn ± 3 ζ fn) [-]."
    )


class MachineSection(_Model):
    modes: list[FittedMode]
    overall_fit_error: float = Field(description="Relative RMS residual over every FRF [-].")
    frfs: list[str] = Field(description="Ids of the FRFs fitted.")


class MeanForce(_Model):
    cut: str
    feed_per_tooth_mm: float
    axial_depth_mm: float
    workpiece_temperature_degc: float
    fx_n: float | None
    fy_n: float | None
    fz_n: float | None
    fitted_fx_n: float
    fitted_fy_n: float
    fitted_fz_n: float


class CuttingSection(_Model):
    kt_n_per_mm2: float
    kr_n_per_mm2: float
    ka_n_per_mm2: float | None = Field(None, description="Null without Fz recordings.")
    kte_n_per_mm: float
    kre_n_per_mm: float
    kae_n_per_mm: float | None = None
    intervals_95: dict[str, list[float]] = Field(description="95 % confidence interval per coefficient.")
    reference_temperature_degc: float | None = Field(
        None, description="Temperature the coefficients hold at when a temperature law was fitted [degC]."
    )
    residual_rms_n: float
    cuts_used: list[str]
    mean_forces: list[MeanForce]
    edge_terms_identified: bool | None = Field(
        None, description="Whether the cuts identify edge terms (nested-model F-test); if not, they are 0."
    )
    edge_test_p_value: float | None = Field(None, description="p-value of that test (null: not testable).")


class TemperatureLawSection(_Model):
    scale_c_per_degc: float
    exponent_b: float
    intervals_95: dict[str, list[float]]
    reference_temperature_degc: float
    temperatures_degc: list[float]


class CutReport(_Model):
    id: str
    label: Literal["stable", "chatter"]
    sims_ratio: float
    chatter_frequency_hz: float | None
    recorded_label: Literal["stable", "chatter"] | None
    channel: str


class AgreementSection(_Model):
    table: dict[str, dict[str, int]] = Field(description="table[recorded][classified] counts.")
    agree: int
    labelled: int
    rate: float | None


class PredictedBoundary(_Model):
    """The predicted boundary at one operating condition of the campaign."""

    radial_depth_mm: float
    milling: Literal["down", "up"]
    workpiece_temperature_degc: float
    cuts: list[str] = Field(description="Cuts made at this condition.")
    lobes: spec.LobeResult = Field(description="Boundary over the campaign's speeds (millstab.lobes-result/1).")


class PredictedCut(_Model):
    id: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    axial_depth_limit_mm: float | None = Field(
        description="Predicted limit at the cut's speed and condition [mm]; null: stable up to max_axial_depth_mm."
    )
    predicted_label: Literal["stable", "chatter"]
    observed_label: Literal["stable", "chatter"] | None = Field(
        description="Classified label of the cut's signals, else its recorded label."
    )


class PredictedStability(_Model):
    """Stability predicted by a model for the campaign's cuts."""

    model: Literal["identified", "nominal"] = Field(description="Which model predicts.")
    identified: list[str] = Field(
        description='Parts of the nominal model replaced by identified ones ("machine.modes", "cutting", '
        '"temperature_law").'
    )
    method: str = Field(description="Stability method (compute_lobes).")
    max_axial_depth_mm: float
    system: spec.System = Field(description="The model's system, ready for a lobe request.")
    boundaries: list[PredictedBoundary]
    cuts: list[PredictedCut]
    agreement: AgreementSection | None = Field(
        None, description="table[observed][predicted] over the cuts with an observed label."
    )


class IdentificationReport(_Model):
    """An identification report (``millstab.identification/1``)."""

    format: Literal["millstab.identification/1"] = REPORT_FORMAT
    machine: MachineSection | None = None
    joints: JointsSection | None = Field(
        None, description="Joint parameters of the campaign's multi-body machine fitted to its FRFs at axis positions.")
    cutting: CuttingSection | None = None
    temperature_law: TemperatureLawSection | None = None
    cuts: list[CutReport] = Field(default_factory=list)
    agreement: AgreementSection | None = None
    predicted_stability: PredictedStability | None = Field(
        None, description="Boundary of the identified model (the nominal one when nothing was identified)."
    )
    nominal_stability: PredictedStability | None = Field(
        None, description="Boundary of the nominal model, when predicted_stability is the identified one."
    )
    notes: list[str] = Field(default_factory=list, description="Why a section is absent, in words.")
    provenance: spec.Provenance | None = Field(None, description="Set by the web service and the CLI.")


def _direction(d: np.ndarray):
    for k in range(3):
        if abs(d[k]) > 1 - 1e-9:
            return "xyz"[k]
    return [float(v) for v in d]


def _opt(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def solve_identification(
    campaign: CampaignData | str | os.PathLike | bytes | BinaryIO,
    progress: Callable[[float], None] | None = None,
    lobe_method: str | None = "zoa",
) -> IdentificationReport:
    """Identify machine modes, cutting coefficients and labels from a campaign.

    Parameters
    ----------
    campaign : CampaignData, path, zip bytes or binary file
        A loaded campaign or anything :func:`~solver.io.read_campaign` reads.
    progress : callable, optional
        Called with the fraction done in [0, 1]; may raise :class:`~solver.errors.Cancelled`.
    lobe_method : str or None
        Stability method of the predicted boundary (a name of
        :data:`solver.stability.METHODS` or ``"auto"``); None: no prediction. The
        default ZOA takes milliseconds per condition.

    Returns
    -------
    IdentificationReport
    """
    data = campaign if isinstance(campaign, CampaignData) else read_campaign(campaign)
    notes: list[str] = []
    data = remove_baselines(data, notes)
    c = data.campaign
    tick = progress or (lambda f: None)
    tick(0.0)

    machine = None
    tool_frfs = [f for f in c.frfs if f.location == "tool" and f.body is None and f.point_mm is None]
    at = sorted({tuple(sorted((f.axes_mm or {}).items())) for f in tool_frfs})
    if len(at) > 1:
        # the tool-point modes change with the axes: one modal fit is of one position
        first = tool_frfs[0].axes_mm or {}
        tool_frfs = [f for f in tool_frfs if (f.axes_mm or {}) == first]
        notes.append(f"machine: tool-point FRFs at {len(at)} axis positions; the modes are fitted at the first "
                     f"({', '.join(f'{a} = {v:g} mm' for a, v in sorted(first.items())) or 'home'})")
    if tool_frfs:
        try:
            fit = fit_modes([data.frfs[f.id] for f in tool_frfs])
        except InvalidInputError as exc:
            notes.append(f"machine: modal fit failed ({exc})")
        else:
            m = fit.modes
            machine = MachineSection(
                modes=[
                    FittedMode(
                        frequency_hz=float(m.omega_n[j] / (2 * np.pi)), damping_ratio=float(m.zeta[j]),
                        stiffness_n_per_m=float(m.stiffness[j]), direction=_direction(m.direction[j]),
                        fit_error=float(fit.mode_error[j]),
                    )
                    for j in range(m.count)
                ],
                overall_fit_error=fit.overall_error,
                frfs=[f.id for f in tool_frfs],
            )
    else:
        notes.append("machine: no tool-point FRF in the campaign")
    tick(0.2)

    joints = None
    if c.machine_multibody is not None:
        try:
            joints = identify_campaign_joints(data)
        except InvalidInputError as exc:
            notes.append(f"joints: fit failed ({exc})")
        else:
            if joints is None:
                notes.append("joints: no FRF gives the axis positions of its measurement (frfs[].axes_mm)")
            elif joints.note is not None:
                notes.append(f"joints: {joints.note}")
    tick(0.3)

    cal = calibrate_campaign(data)
    cal_notes = [n for n in cal.notes if not n.startswith("machine:")]
    reports: list[CutReport] = []
    samples: list[MeanForceSample] = []
    planned: dict[str, tuple[float, float]] = {}
    entries = {cut.id: cut for cut in c.cuts}
    for i, (cid, cc) in enumerate(cal.cuts.items()):
        cut = entries[cid]
        f = cc.features
        reports.append(CutReport(
            id=cid, label=cc.label, sims_ratio=float(min(cc.ratio, 1e6)),
            chatter_frequency_hz=_opt(cc.chatter_frequency) if cc.label == "chatter" else None,
            recorded_label=cut.label, channel=f.channel,
        ))
        op = c.operation_of(cut)
        if cc.label == "stable" and cut.label != "chatter" and op is not None:
            s = _mean_forces(cut, op, f, c.model.system.tool, cc.zeroed)
            if s is not None:
                samples.append(s)
                planned[cut.id] = (op.feed_per_tooth_mm, cut.axial_depth_mm)
        tick(0.3 + 0.5 * (i + 1) / max(len(cal.cuts), 1))

    cutting = law_section = None
    edges = cal.coefficients is not None and bool(cal.coefficients.edge_test.identified)
    edge_test = None if cal.coefficients is None else cal.coefficients.edge_test
    feeds = {round(s.feed_per_tooth, 12) for s in samples}
    temps = {round(s.temperature, 9) for s in samples}
    if len(temps) >= 2 and min(temps) > 0 and len(samples) >= 3 and (len(feeds) >= 2 or not edges):
        law = fit_temperature_law(samples, edges=edges)
        coef, t_ref = law.coefficients, law.reference_temperature
        law_section = TemperatureLawSection(
            scale_c_per_degc=law.scale_c, exponent_b=law.exponent_b,
            intervals_95={"exponent_b": [law.b_interval[0], law.b_interval[1]]},
            reference_temperature_degc=t_ref, temperatures_degc=[float(t) for t in law.temperatures],
        )
        factor = [(s.temperature / t_ref) ** (-law.exponent_b) for s in samples]
        cutting = _cutting_section(coef, samples, factor, t_ref, edges, edge_test, planned)
        # the temperature law uses the cuts at every temperature
        cal_notes = [n for n in cal_notes if "(the most frequent temperature)" not in n]
    elif cal.coefficients is not None:
        coef = cal.coefficients
        used = [s for s in samples if s.cut_id in set(coef.cut_ids)]
        cutting = _cutting_section(coef, used, [1.0] * len(used), cal.reference_temperature if len(temps) > 1 else None,
                                   edges, edge_test, planned)
    elif cal.cuts:
        notes.append("cutting: needs force signals of two or more stable cuts")
    notes.extend(cal_notes)
    tick(0.9)

    agree = None
    if reports:
        a = agreement([r.recorded_label for r in reports], [r.label for r in reports])
        agree = AgreementSection(table=a.table, agree=a.agree, labelled=a.labelled, rate=_opt(a.rate))

    predicted = nominal = None
    if lobe_method is not None and c.model is not None and c.cuts:
        observed = {cut.id: cut.label for cut in c.cuts}
        observed.update({r.id: r.label for r in reports})
        system, parts = _identified_system(c, machine, cutting, law_section, notes)
        predicted = _predict(c, system, "identified" if parts else "nominal", parts, lobe_method, observed, notes)
        tick(0.95)
        if parts:
            nominal = _predict(c, c.model.system, "nominal", [], lobe_method, observed, notes)
    elif lobe_method is not None and c.model is None and c.cuts:
        notes.append("predicted_stability: the campaign has no model to predict with")
    tick(1.0)
    return IdentificationReport(
        machine=machine, joints=joints, cutting=cutting, temperature_law=law_section, cuts=reports, agreement=agree,
        predicted_stability=predicted, nominal_stability=nominal, notes=notes,
    )


def _identified_system(c: Campaign, machine, cutting, law_section, notes: list[str]):
    """The nominal system with the identified parts in place, and the names of those parts."""
    doc = c.model.system.model_dump()
    parts = []
    if machine is not None and machine.modes:
        doc["machine"] = {"modes": [m.model_dump(exclude={"fit_error"}) for m in machine.modes], "frf": None}
        parts.append("machine.modes")
    if cutting is not None and cutting.kt_n_per_mm2 > 0:
        cut = doc["cutting"]
        # edge coefficients do not enter the linear stability problem; a slightly negative fitted
        # value (noise around zero) is clipped to the wire format's range
        cut["kt_n_per_mm2"] = cutting.kt_n_per_mm2
        cut["kr_n_per_mm2"] = max(cutting.kr_n_per_mm2, 0.0)
        cut["kte_n_per_mm"] = max(cutting.kte_n_per_mm, 0.0)
        cut["kre_n_per_mm"] = max(cutting.kre_n_per_mm, 0.0)
        if cutting.ka_n_per_mm2 is not None:
            cut["ka_n_per_mm2"] = cutting.ka_n_per_mm2
            cut["kae_n_per_mm"] = cutting.kae_n_per_mm or 0.0
        parts.append("cutting")
        if law_section is not None:
            cut["temperature_law"] = {"scale_c_per_degc": law_section.scale_c_per_degc,
                                      "exponent_b": law_section.exponent_b}
            parts.append("temperature_law")
    if not parts:
        return c.model.system, parts
    try:
        return spec.System.model_validate(doc), parts
    except ValueError as exc:
        notes.append(f"predicted_stability: the identified model is not a valid system ({exc}); nominal used")
        return c.model.system, []


def _predict(c: Campaign, system: spec.System, which: str, parts: list[str], method: str,
             observed: dict[str, str | None], notes: list[str]) -> PredictedStability | None:
    """Boundary of ``system`` at each operating condition of the cuts, and each cut's prediction."""
    from ..stability import compute_lobes

    groups: dict[tuple, list] = {}
    for cut in c.cuts:
        op = c.operation_of(cut)
        if op is not None:
            groups.setdefault((op.radial_depth_mm, op.milling, op.workpiece_temperature_degc), []).append((cut, op))
    ordered = sorted(groups.items(), key=lambda kv: -len(kv[1]))
    if len(ordered) > MAX_CONDITIONS:
        left = sum(len(v) for _, v in ordered[MAX_CONDITIONS:])
        notes.append(f"{which}_stability: {left} cuts at rarer operating conditions have no boundary")
        ordered = ordered[:MAX_CONDITIONS]
    rpm = np.array([cut.spindle_speed_rpm for cut in c.cuts])
    lo, hi = float(rpm.min()), float(rpm.max())
    if hi < 1.02 * lo:
        lo, hi = 0.95 * lo, 1.05 * hi  # a single speed: show the lobe around it
    deepest = max(cut.axial_depth_mm for cut in c.cuts)
    max_depth = min(1000.0, max(PREDICTION_MIN_DEPTH, PREDICTION_DEPTH_FACTOR * deepest))
    boundaries, predictions = [], []
    for (ae, milling, temp), items in ordered:
        speeds = np.unique(np.concatenate([np.linspace(lo, hi, PREDICTION_SPEEDS),
                                           [cut.spindle_speed_rpm for cut, _ in items]]))
        op = items[0][1]
        try:
            spec._check_pair(system, op)  # e.g. an identified temperature law needs T > 0 degC
            si = assemble_system(spec.system_to_si(system, op))
            lobes = compute_lobes(si, speeds * 2 * np.pi / 60.0, max_depth * 1e-3, method)
        except (InvalidInputError, ValueError) as exc:
            notes.append(f"{which}_stability: no boundary at a_e = {ae:g} mm, {milling}, {temp:g} degC ({exc})")
            continue
        result = spec.lobe_result_from(lobes)
        boundaries.append(PredictedBoundary(
            radial_depth_mm=ae, milling=milling, workpiece_temperature_degc=temp,
            cuts=[cut.id for cut, _ in items], lobes=result,
        ))
        for cut, _ in items:
            lim = result.boundary[int(np.searchsorted(speeds, cut.spindle_speed_rpm))].axial_depth_limit_mm
            predictions.append(PredictedCut(
                id=cut.id, spindle_speed_rpm=cut.spindle_speed_rpm, axial_depth_mm=cut.axial_depth_mm,
                axial_depth_limit_mm=lim,
                predicted_label="chatter" if lim is not None and cut.axial_depth_mm >= lim else "stable",
                observed_label=observed.get(cut.id),
            ))
    if not boundaries:
        return None
    a = agreement([p.observed_label for p in predictions], [p.predicted_label for p in predictions])
    return PredictedStability(
        model=which, identified=parts, method=boundaries[0].lobes.method, max_axial_depth_mm=max_depth,
        system=system, boundaries=boundaries, cuts=predictions,
        agreement=AgreementSection(table=a.table, agree=a.agree, labelled=a.labelled, rate=_opt(a.rate))
        if a.labelled else None,
    )


def _mean_forces(cut, op: spec.Operation, features, tool: spec.Tool, zeroed: bool | None = None
                 ) -> MeanForceSample | None:
    """Mean forces of a stable cut over the criterion's whole revolutions, with its geometry."""
    mf = features.mean_force
    if not ({"Fx_N", "Fy_N"} & set(mf)):
        return None
    geo = spec.operation_to_si(op)
    entry, exit_ = geo.immersion_angles(tool.diameter_mm * 1e-3)
    return MeanForceSample(
        cut_id=cut.id, flutes=tool.flutes, axial_depth=cut.axial_depth_mm * 1e-3, feed_per_tooth=geo.feed_per_tooth,
        entry=entry, exit=exit_, temperature=op.workpiece_temperature_degc,
        force=np.array([mf.get(n, np.nan) for n in ("Fx_N", "Fy_N", "Fz_N")]),
        spindle_speed=float(cut.spindle_speed_rpm), zeroed=zeroed,
    )


_WIRE = {"K_t": ("kt_n_per_mm2", 1e-6), "K_r": ("kr_n_per_mm2", 1e-6), "K_a": ("ka_n_per_mm2", 1e-6),
         "K_te": ("kte_n_per_mm", 1e-3), "K_re": ("kre_n_per_mm", 1e-3), "K_ae": ("kae_n_per_mm", 1e-3)}


def _cutting_section(coef, samples, factor, t_ref, edges: bool, test, planned: dict) -> CuttingSection:
    """The cutting section; ``planned``: cut id -> (feed per tooth, axial depth) as the campaign
    gives them [mm], for the mean-force rows (through SI and back 0.12 reads 0.12000000000000001)."""
    vals, ints = {}, {}
    for k, name in enumerate(COEFFICIENTS):
        wire, scale = _WIRE[name]
        held = not edges and k in (3, 4, 5) and coef.identified[k - 3]
        if held:
            # an edge term the cuts do not identify is held at zero
            vals[wire] = 0.0
            ints[wire] = [0.0, 0.0]
        elif coef.identified[k]:
            vals[wire] = float(coef.values[k] * scale)
            if np.all(np.isfinite(coef.intervals[k])):
                ints[wire] = [float(coef.intervals[k, 0] * scale), float(coef.intervals[k, 1] * scale)]
        else:
            vals[wire] = None
    K = np.nan_to_num(coef.values)
    mf = []
    for s, fac in zip(samples, factor):
        pred = mean_force_design(s.flutes, s.axial_depth, s.feed_per_tooth, s.entry, s.exit) @ K * fac
        mf.append(MeanForce(
            cut=s.cut_id, feed_per_tooth_mm=planned[s.cut_id][0], axial_depth_mm=planned[s.cut_id][1],
            workpiece_temperature_degc=s.temperature,
            fx_n=_opt(s.force[0]), fy_n=_opt(s.force[1]), fz_n=_opt(s.force[2]),
            fitted_fx_n=float(pred[0]), fitted_fy_n=float(pred[1]), fitted_fz_n=float(pred[2]),
        ))
    return CuttingSection(
        **vals, intervals_95=ints, reference_temperature_degc=t_ref, residual_rms_n=coef.residual_rms,
        cuts_used=[s.cut_id for s in samples], mean_forces=mf, edge_terms_identified=edges,
        edge_test_p_value=_opt(test.p_value) if test is not None else None,
    )


__all__ = ["IdentificationReport", "solve_identification"]
