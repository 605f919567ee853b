"""Charts of a diagnosis report: lobes before and after the correction with the cuts, per
operating condition, and the hypotheses' change of BIC."""

from __future__ import annotations

import html as _html

import plotly.graph_objects as go

from solver.diagnose.report import BoundarySection, DiagnosisReport
from .lobes import lobe_figure


def boundary_figure(report: DiagnosisReport, boundary: BoundarySection) -> go.Figure:
    """Lobes of the corrected model at one condition, the nominal boundary dashed, the cuts overlaid.

    Parameters
    ----------
    report : DiagnosisReport
    boundary : BoundarySection
        One of ``report.boundaries``.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    ids = set(boundary.cuts)
    cuts = [
        {"id": c.id, "spindle_speed_rpm": c.spindle_speed_rpm, "axial_depth_mm": c.axial_depth_mm,
         "label": c.label or "unknown", "chatter_frequency_hz": c.chatter_frequency_hz}
        for c in report.cuts if c.id in ids
    ]
    fig = lobe_figure(boundary.after, cuts=cuts)
    pts = boundary.before.boundary
    fig.add_trace(
        go.Scatter(
            x=[p.spindle_speed_rpm for p in pts],
            y=[p.axial_depth_limit_mm for p in pts],
            mode="lines", line=dict(width=2, dash="dash", color="#e67e22"),
            name="nominal boundary (before)",
            hovertemplate="speed %{x:.0f} rpm<br>depth %{y:.4g} mm<extra>nominal</extra>",
        ),
        row=1, col=1,
    )
    sel = ", ".join(report.selected)
    # two lines, the condition under the headline: one line was cut at the chart's width
    fig.update_layout(title=(
        f"Corrected ({sel}) vs nominal<br><sup>workpiece {boundary.workpiece}, "
        f"{boundary.workpiece_temperature_degc:g} °C, a_e = {boundary.radial_depth_mm:g} mm, "
        f"{boundary.milling} milling</sup>"
    ), margin=dict(t=100))
    return fig


def ordered_boundaries(report: DiagnosisReport) -> list[BoundarySection]:
    """The report's conditions coolest first (then by workpiece, radial depth, milling)."""
    return sorted(report.boundaries, key=lambda b: (b.workpiece_temperature_degc, b.workpiece,
                                                    b.radial_depth_mm, b.milling))


def hypotheses_figure(report: DiagnosisReport) -> go.Figure:
    """Change of BIC of every hypothesis, by selection round (negative: the data favour it)."""
    hs = report.hypotheses
    fig = go.Figure(go.Bar(
        x=[f"{h.step}: {h.effect}" for h in hs], y=[h.delta_bic for h in hs],
        marker_color=["#27ae60" if h.selected else "#95a5a6" for h in hs],
        customdata=[[h.cross_validated_gain] for h in hs],
        hovertemplate="%{x}<br>delta BIC %{y:.1f}<br>CV gain %{customdata[0]:.3g} nats/obs<extra></extra>",
    ))
    fig.update_layout(title="Hypotheses: change of BIC (selected in green)", yaxis_title="delta BIC",
                      xaxis_title="round: effect")
    return fig


def diagnosis_page(report: DiagnosisReport, title: str = "diagnosis") -> str:
    """A self-contained HTML page: findings, before/after metrics, lobes per condition, hypotheses."""
    figs = [boundary_figure(report, b) for b in ordered_boundaries(report)]
    if report.hypotheses:
        figs.append(hypotheses_figure(report))
    from .page import figure_page

    esc = _html.escape
    where = "".join(f"<li>{esc(w.what)}{'' if w.significant else ' (within noise)'}</li>" for w in report.where)
    b, a = report.fit.before, report.fit.after

    def num(v):
        return "n/a" if v is None else f"{v:.3f}"

    table = (
        "<table><tr><th></th><th>label accuracy</th><th>force nrmse</th></tr>"
        f"<tr><td>nominal</td><td>{num(b.label_accuracy)}</td><td>{num(b.force_nrmse)}</td></tr>"
        f"<tr><td>corrected</td><td>{num(a.label_accuracy)}</td><td>{num(a.force_nrmse)}</td></tr></table>"
    )
    intro = (f"<p>selected: <b>{esc(', '.join(report.selected))}</b></p>"
             f"<h2>Where the nominal model misses</h2><ul>{where or '<li>nowhere</li>'}</ul>"
             f"<h2>Fit</h2>{table}")
    return figure_page(f"Diagnosis: {title}", figs, intro)
