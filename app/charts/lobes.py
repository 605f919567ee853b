"""The stability lobe chart: lobes, their lower envelope (the boundary), recorded cuts, and the
chatter frequency along the boundary on a second panel."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from solver import spec

#: display unit -> factor from mm
DEPTH_UNITS = {"mm": 1.0, "um": 1e3, "m": 1e-3}

#: marker of a recorded cut per label
_CUT_STYLE = {
    "stable": dict(symbol="circle", color="#2ca02c"),
    "chatter": dict(symbol="x", color="#d62728"),
    "marginal": dict(symbol="diamond", color="#ff7f0e"),
}
_OTHER_CUT = dict(symbol="square", color="#7f7f7f")


def _get(cut: Any, name: str, default: Any = None) -> Any:
    if isinstance(cut, Mapping):
        return cut.get(name, default)
    return getattr(cut, name, default)


def lobe_figure(
    result: spec.LobeResult,
    cuts: Iterable[Any] | None = None,
    depth_unit: str = "mm",
) -> go.Figure:
    """Stability lobe diagram of a lobe result.

    Parameters
    ----------
    result : LobeResult
        The result (``millstab.lobes-result/1``).
    cuts : iterable, optional
        Recorded cuts to overlay: mappings or objects with ``spindle_speed_rpm``,
        ``axial_depth_mm``, ``label`` (``"stable"``, ``"chatter"``, ...) and optionally ``id``.
    depth_unit : str
        Display unit of the axial depth: ``"mm"``, ``"um"`` or ``"m"``.

    Returns
    -------
    plotly.graph_objects.Figure
        Row 1: each lobe (frequency-domain methods), the boundary and the cuts; row 2: the chatter
        frequency along the boundary, Hopf and flip points apart. Every trace's hover text gives
        speed, depth and chatter frequency.
    """
    if depth_unit not in DEPTH_UNITS:
        raise ValueError(f"depth_unit: got {depth_unit!r}, expected one of {', '.join(DEPTH_UNITS)}")
    scale = DEPTH_UNITS[depth_unit]
    fig = make_subplots(
        rows=2, cols=1, shared_xaxes=True, row_heights=[0.7, 0.3], vertical_spacing=0.06,
        subplot_titles=("Stability lobes", "Chatter frequency at the boundary"),
    )
    for i, lobe in enumerate(result.lobes or []):
        # one legend entry for all the grey lobes; each lobe's number is in its hover text
        fig.add_trace(
            go.Scatter(
                x=lobe.spindle_speed_rpm,
                y=[d * scale for d in lobe.axial_depth_mm],
                customdata=[[f] for f in lobe.chatter_frequency_hz],
                mode="lines",
                line=dict(width=1, color="#9aa5b1"),
                name="lobes (one per lobe number)",
                legendgroup="lobes",
                showlegend=i == 0,
                hovertemplate=(
                    "speed %{x:.0f} rpm<br>depth %{y:.4g} " + depth_unit
                    + f"<br>frequency %{{customdata[0]:.1f}} Hz<extra>lobe {lobe.lobe_number}</extra>"
                ),
            ),
            row=1, col=1,
        )
    pts = result.boundary
    speeds = [p.spindle_speed_rpm for p in pts]
    fig.add_trace(
        go.Scatter(
            x=speeds,
            y=[None if p.axial_depth_limit_mm is None else p.axial_depth_limit_mm * scale for p in pts],
            customdata=[[p.chatter_frequency_hz, p.bifurcation or "stable"] for p in pts],
            mode="lines",
            line=dict(width=2.5, color="#1f4e79"),
            name=f"boundary ({result.method})",
            hovertemplate=(
                "speed %{x:.0f} rpm<br>depth %{y:.4g} " + depth_unit
                + "<br>frequency %{customdata[0]:.1f} Hz<br>%{customdata[1]}<extra>boundary</extra>"
            ),
        ),
        row=1, col=1,
    )
    for kind, symbol, color in (("hopf", "circle", "#1f4e79"), ("flip", "triangle-up", "#c0392b")):
        sel = [p for p in pts if p.bifurcation == kind and p.chatter_frequency_hz is not None]
        if not sel:
            continue
        fig.add_trace(
            go.Scatter(
                x=[p.spindle_speed_rpm for p in sel],
                y=[p.chatter_frequency_hz for p in sel],
                customdata=[[p.axial_depth_limit_mm * scale] for p in sel],
                mode="markers",
                marker=dict(symbol=symbol, size=5, color=color),
                name=f"{kind} chatter",
                hovertemplate=(
                    "speed %{x:.0f} rpm<br>depth %{customdata[0]:.4g} " + depth_unit
                    + "<br>frequency %{y:.1f} Hz<extra>" + kind + "</extra>"
                ),
            ),
            row=2, col=1,
        )
    by_label: dict[str, list[Any]] = {}
    for cut in cuts or []:
        by_label.setdefault(str(_get(cut, "label", "unknown")), []).append(cut)
    for label, group in by_label.items():
        style = _CUT_STYLE.get(label, _OTHER_CUT)
        fig.add_trace(
            go.Scatter(
                x=[_get(c, "spindle_speed_rpm") for c in group],
                y=[_get(c, "axial_depth_mm") * scale for c in group],
                customdata=[[_get(c, "id", ""), _get(c, "chatter_frequency_hz")] for c in group],
                mode="markers",
                marker=dict(size=8, line=dict(width=1), **style),
                name=f"cuts: {label}",
                hovertemplate=(
                    "cut %{customdata[0]}<br>speed %{x:.0f} rpm<br>depth %{y:.4g} " + depth_unit
                    + "<br>frequency %{customdata[1]} Hz<extra>" + label + "</extra>"
                ),
            ),
            row=1, col=1,
        )
    finite = [p.axial_depth_limit_mm * scale for p in pts if p.axial_depth_limit_mm is not None]
    # lobes are drawn above the boundary too; keep the boundary, not the lobe tops, in view
    top = max(finite) * 1.6 if finite else 1.0
    fig.update_yaxes(range=[0, top], row=1, col=1)
    free = [p for p in pts if p.axial_depth_limit_mm is None]
    if free:
        # no limit up to the depth searched: marked along the top of the view, not left as a gap
        fig.add_trace(
            go.Scatter(
                x=[p.spindle_speed_rpm for p in free], y=[top * 0.97] * len(free),
                mode="markers", marker=dict(symbol="triangle-up", size=7, color="#2ca02c"),
                name="stable up to the depth searched",
                hovertemplate="speed %{x:.0f} rpm<br>stable up to the maximum depth searched<extra></extra>",
            ),
            row=1, col=1,
        )
    fig.update_yaxes(title_text=f"axial depth [{depth_unit}]", rangemode="tozero", row=1, col=1)
    fig.update_yaxes(title_text="frequency [Hz]", row=2, col=1)
    fig.update_xaxes(title_text="spindle speed [rpm]", row=2, col=1)
    # the legend right of the panels, clear of the speed axis' title
    fig.update_layout(hovermode="closest", legend=dict(orientation="v", x=1.02, xanchor="left", y=1, yanchor="top"),
                      margin=dict(t=50, l=60, r=20, b=60))
    return fig
