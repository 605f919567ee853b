"""Charts of an identification: measured vs fitted FRFs, the mean-force regression, and the
stability chart with the recorded cuts (stable/chatter markers) overlaid on the boundary the
identified model predicts (and the nominal model's, dashed)."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from solver import spec
from solver.dynamics.modal_fit import synthesize_frf
from solver.io.campaign import CampaignData
from solver.identify.report import IdentificationReport, PredictedBoundary
from .lobes import lobe_figure

_LABEL_STYLE = {
    "stable": dict(symbol="circle", color="#2a9d8f"),
    "chatter": dict(symbol="x", color="#d62828"),
    "unknown": dict(symbol="circle-open", color="#888888"),
}


def frf_figure(report: IdentificationReport, data: CampaignData, frequency_units: str = "Hz") -> go.Figure:
    """Magnitude and phase of each measured tool-point FRF with the fitted modal model.

    Parameters
    ----------
    report : IdentificationReport
        Its ``machine.modes`` give the fitted curve (modes only, without residual terms).
    data : CampaignData
        The measured FRFs.
    frequency_units : str
        ``"Hz"`` or ``"kHz"`` on the x axis.
    """
    scale = 1e-3 if frequency_units == "kHz" else 1.0
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, row_heights=[0.65, 0.35], vertical_spacing=0.05)
    modes = None
    if report.machine is not None and report.machine.modes:
        modes = spec.modes_to_si([spec.Mode(**m.model_dump(exclude={"fit_error"})) for m in report.machine.modes])
    for f in data.campaign.frfs:
        if f.location != "tool":
            continue
        m = data.frfs[f.id]
        x = m.freq * scale
        name = f"{f.id} ({f.response}{f.excitation})"
        fig.add_trace(go.Scatter(x=x, y=np.abs(m.receptance), name=f"{name} measured", mode="lines",
                                 legendgroup=f.id), row=1, col=1)
        fig.add_trace(go.Scatter(x=x, y=np.degrees(np.angle(m.receptance)), name=f"{name} measured phase",
                                 mode="lines", legendgroup=f.id, showlegend=False), row=2, col=1)
        if modes is not None:
            g = synthesize_frf(modes, m.freq, f.excitation, f.response)
            fig.add_trace(go.Scatter(x=x, y=np.abs(g), name=f"{name} fitted", mode="lines",
                                     line=dict(dash="dash"), legendgroup=f.id), row=1, col=1)
            fig.add_trace(go.Scatter(x=x, y=np.degrees(np.angle(g)), name=f"{name} fitted phase", mode="lines",
                                     line=dict(dash="dash"), legendgroup=f.id, showlegend=False), row=2, col=1)
    fig.update_yaxes(type="log", title_text="|receptance| [m/N]", row=1, col=1)
    fig.update_yaxes(title_text="phase [deg]", range=[-185, 185], row=2, col=1)
    fig.update_xaxes(title_text=f"frequency [{frequency_units}]", row=2, col=1)
    fig.update_layout(title="Tool-point FRF: measured and fitted")
    return fig


def coefficient_figure(report: IdentificationReport) -> go.Figure:
    """Mean force per unit axial depth against feed per tooth: measured points and the fit."""
    fig = go.Figure()
    cut = report.cutting
    if cut is None:
        fig.update_layout(title="Cutting coefficients: too few stable cuts with forces")
        return fig
    for comp, color in (("x", "#1d3557"), ("y", "#e76f51"), ("z", "#2a9d8f")):
        pts = [m for m in cut.mean_forces if getattr(m, f"f{comp}_n") is not None]
        if not pts:
            continue
        feed = [m.feed_per_tooth_mm for m in pts]
        meas = [getattr(m, f"f{comp}_n") / m.axial_depth_mm for m in pts]
        fit = [getattr(m, f"fitted_f{comp}_n") / m.axial_depth_mm for m in pts]
        text = [f"{m.cut}, {m.workpiece_temperature_degc:g} degC" for m in pts]
        fig.add_trace(go.Scatter(x=feed, y=meas, mode="markers", name=f"F{comp} measured", text=text,
                                 marker=dict(color=color)))
        order = np.argsort(feed)
        fig.add_trace(go.Scatter(x=np.asarray(feed)[order], y=np.asarray(fit)[order], mode="lines+markers",
                                 name=f"F{comp} fitted", line=dict(color=color, dash="dash"),
                                 marker=dict(symbol="line-ew-open", color=color)))
    if cut.edge_terms_identified is False:
        edges = "edge terms 0 (not identified by the cuts)"
    else:
        edges = f"Kte = {cut.kte_n_per_mm:.1f}, Kre = {cut.kre_n_per_mm:.1f} N/mm"
    title = f"Mean forces: Kt = {cut.kt_n_per_mm2:.0f}, Kr = {cut.kr_n_per_mm2:.0f} N/mm^2, {edges}"
    fig.update_layout(title=title, xaxis_title="feed per tooth [mm]", yaxis_title="mean force / axial depth [N/mm]")
    return fig


def stability_chart(
    data: CampaignData,
    report: IdentificationReport | None = None,
    lobes: spec.LobeResult | None = None,
) -> go.Figure:
    """Recorded cuts on the speed-depth plane, one marker per label and temperature.

    Parameters
    ----------
    data : CampaignData
    report : IdentificationReport, optional
        When given, a cut that has a classification is drawn with its classified label and its
        recorded label in the hover text; label-only cuts keep their recorded label.
    lobes : LobeResult, optional
        A predicted boundary drawn as a line.
    """
    fig = go.Figure()
    if lobes is not None:
        fig.add_trace(go.Scatter(
            x=[p.spindle_speed_rpm for p in lobes.boundary],
            y=[p.axial_depth_limit_mm for p in lobes.boundary],
            mode="lines", name=f"predicted limit ({lobes.method})", line=dict(color="#264653"),
        ))
    classified = {} if report is None else {c.id: c for c in report.cuts}
    c = data.campaign
    default_t = None if c.model is None else c.model.operation.workpiece_temperature_degc
    groups: dict[tuple, list] = {}
    for cut in c.cuts:
        t = cut.workpiece_temperature_degc if cut.workpiece_temperature_degc is not None else default_t
        cls = classified.get(cut.id)
        label = cls.label if cls is not None else (cut.label or "unknown")
        groups.setdefault((label, t), []).append((cut, cls))
    for (label, t), items in sorted(groups.items(), key=lambda kv: (str(kv[0][1]), kv[0][0])):
        style = dict(_LABEL_STYLE[label])
        temp = "" if t is None else f" at {t:g} degC"
        text = [
            f"{cut.id}: recorded {cut.label or 'unknown'}"
            + ("" if cls is None else f", classified {cls.label} (ratio {cls.sims_ratio:.2f})")
            for cut, cls in items
        ]
        fig.add_trace(go.Scatter(
            x=[cut.spindle_speed_rpm for cut, _ in items], y=[cut.axial_depth_mm for cut, _ in items],
            mode="markers", name=f"{label}{temp}", text=text, hoverinfo="text+x+y",
            marker=dict(symbol=style["symbol"], color=style["color"], size=9,
                        opacity=1.0 if t is None or t == default_t else 0.6),
        ))
    fig.update_layout(title="Stability chart with recorded cuts", xaxis_title="spindle speed [rpm]",
                      yaxis_title="axial depth [mm]")
    return fig


def _condition(b: PredictedBoundary) -> str:
    return f"a_e = {b.radial_depth_mm:g} mm, {b.milling} milling, {b.workpiece_temperature_degc:g} degC"


def predicted_stability_charts(report: IdentificationReport, data: CampaignData) -> list[go.Figure]:
    """One lobe chart per operating condition of the prediction, with that condition's cuts.

    Each chart is :func:`~app.charts.lobes.lobe_figure` of the predicted boundary (lobes,
    boundary, chatter frequency) with the cuts drawn by their observed label (classified from the
    signals, else recorded) and the nominal model's boundary dashed when the prediction is the
    identified model's. Empty without a prediction.
    """
    ps = report.predicted_stability
    if ps is None:
        return []
    classified = {c.id: c for c in report.cuts}
    by_id = {cut.id: cut for cut in data.campaign.cuts}
    nominal = {} if report.nominal_stability is None else {
        (b.radial_depth_mm, b.milling, b.workpiece_temperature_degc): b for b in report.nominal_stability.boundaries}
    figs = []
    for b in ps.boundaries:
        cuts = []
        for p in ps.cuts:
            if p.id not in b.cuts:
                continue
            cls = classified.get(p.id)
            freq = cls.chatter_frequency_hz if cls is not None else by_id[p.id].chatter_frequency_hz
            cuts.append({"id": p.id, "spindle_speed_rpm": p.spindle_speed_rpm, "axial_depth_mm": p.axial_depth_mm,
                         "label": p.observed_label or "unknown", "chatter_frequency_hz": freq})
        fig = lobe_figure(b.lobes, cuts=cuts)
        nb = nominal.get((b.radial_depth_mm, b.milling, b.workpiece_temperature_degc))
        if nb is not None:
            fig.add_trace(go.Scatter(
                x=[q.spindle_speed_rpm for q in nb.lobes.boundary],
                y=[q.axial_depth_limit_mm for q in nb.lobes.boundary],
                mode="lines", line=dict(width=1.5, dash="dash", color="#e76f51"),
                name=f"nominal model boundary ({nb.lobes.method})",
            ), row=1, col=1)
        mine = [p for p in ps.cuts if p.id in b.cuts and p.observed_label is not None]
        agree = "" if not mine else (
            f"; prediction agrees with {sum(p.predicted_label == p.observed_label for p in mine)} "
            f"of {len(mine)} labelled cuts")
        fig.update_layout(title=f"Stability chart with recorded cuts: {ps.model} model, {_condition(b)}{agree}",
                          margin=dict(t=100))
        # the campaign's speeds, and every cut in view (lobe_figure frames the boundary only)
        speeds = [q.spindle_speed_rpm for q in b.lobes.boundary]
        pad = 0.02 * (speeds[-1] - speeds[0])
        fig.update_xaxes(range=[speeds[0] - pad, speeds[-1] + pad])
        limits = [q.axial_depth_limit_mm for q in b.lobes.boundary if q.axial_depth_limit_mm is not None]
        tops = [1.15 * c["axial_depth_mm"] for c in cuts] + ([1.6 * max(limits)] if limits else [])
        top = max(tops) if tops else 1.0
        fig.update_yaxes(range=[0, top], row=1, col=1)
        figs.append(fig)
    return figs


def identification_page(report: IdentificationReport, data: CampaignData) -> str:
    """A self-contained HTML page with every chart of the report (plotly.js embedded once)."""
    figs = predicted_stability_charts(report, data) or [stability_chart(data, report)]
    if report.machine is not None:
        figs.insert(0, frf_figure(report, data))
    if report.cutting is not None:
        figs.append(coefficient_figure(report))
    parts = [f.to_html(include_plotlyjs=(i == 0), full_html=False) for i, f in enumerate(figs)]
    title = data.campaign.title or "identification"
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>" + _esc(title) + "</title></head><body>"
        + f"<h1>{_esc(title)}</h1>" + "".join(parts) + "</body></html>\n"
    )


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
