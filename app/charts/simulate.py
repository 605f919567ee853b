"""Charts of a simulation result: force versus time, force spectrum with tooth harmonics and
chatter peaks marked, chip thickness evolution, the dexel surface map, and along a pass the
chatter indicator and the wall's first mode over the tool's position."""

from __future__ import annotations

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from solver import spec

#: most points drawn per time trace (a 1 s recording at 50 kHz would make a heavy page)
MAX_TRACE_POINTS = 20_000
#: revolutions in view when a force chart opens; the range slider below reaches the rest
SHOWN_REVOLUTIONS = 5


def _stride(n: int, limit: int = MAX_TRACE_POINTS) -> int:
    return max(1, -(-n // limit))


def force_figure(result: spec.SimulationResult, time_units: str = "ms") -> go.Figure:
    """Recorded forces on the workpiece versus time.

    Parameters
    ----------
    result : SimulationResult
        A simulation result.
    time_units : str
        ``"ms"`` or ``"s"``.
    """
    scale = {"ms": 1e3, "s": 1.0}[time_units]
    fig = go.Figure()
    for name in ("Fx_N", "Fy_N", "Fz_N"):
        y = result.signals.get(name)
        if not y:
            continue
        k = _stride(len(y))
        t = [i * scale / result.sample_rate_hz for i in range(0, len(y), k)]
        fig.add_trace(go.Scatter(x=t, y=y[::k], mode="lines", name=name.replace("_N", "")))
    title = "Force on the workpiece"
    n = max((len(result.signals.get(c) or []) for c in ("Fx_N", "Fy_N", "Fz_N")), default=0)
    duration = n / result.sample_rate_hz * scale
    if result.spindle_speed_rpm and n:
        # many revolutions drawn at once are a solid band: open on the last few, slider for the rest
        shown = SHOWN_REVOLUTIONS * 60.0 / result.spindle_speed_rpm * scale
        if shown < duration:
            fig.update_xaxes(range=[duration - shown, duration])
            title += f" (last {SHOWN_REVOLUTIONS} revolutions; drag the slider for the others)"
    if result.diverged_at_s is not None:
        title += f" (diverged at {result.diverged_at_s * scale:.4g} {time_units}: the record stops there)"
    fig.update_xaxes(rangeslider=dict(visible=True, thickness=0.08))
    fig.update_layout(title=title, xaxis_title=f"time [{time_units}]", yaxis_title="force [N]")
    if result.note:
        fig.add_annotation(text=result.note, xref="paper", yref="paper", x=0.0, y=1.0, xanchor="left",
                           yanchor="bottom", showarrow=False, font=dict(size=10, color="#d62728"))
    return fig


def spectrum_figure(result: spec.SimulationResult) -> go.Figure:
    """Force amplitude spectrum with the tooth harmonics and the chatter peaks marked."""
    fig = go.Figure()
    s = result.spectrum
    if s is None:
        return fig
    fig.add_trace(go.Scatter(x=s.frequency_hz, y=s.amplitude_n, mode="lines", name=f"|{s.channel[:2]}|"))
    for kind, symbol, color in (("tooth", "triangle-down", "#2ca02c"), ("chatter", "x", "#d62728")):
        pk = [p for p in s.peaks if p.kind == kind]
        if pk:
            fig.add_trace(go.Scatter(
                x=[p.frequency_hz for p in pk], y=[p.amplitude_n for p in pk], mode="markers",
                marker=dict(symbol=symbol, size=10, color=color),
                name="tooth harmonics" if kind == "tooth" else "chatter peaks"))
    verdict = _verdict(result)
    fig.update_layout(
        title=f"Force spectrum ({verdict}, ratio {result.indicators.sims_ratio:.3f})",
        xaxis_title="frequency [Hz]", yaxis_title="amplitude [N]")
    return fig


def _verdict(result: spec.SimulationResult) -> str:
    if result.stable:
        return "stable"
    if result.diverged_at_s is not None:
        return "diverged"
    if result.chatter_frequency_hz is None:
        return "chatter"
    return f"chatter at {result.chatter_frequency_hz:.0f} Hz"


def chip_figure(result: spec.SimulationResult, time_units: str = "ms") -> go.Figure:
    """Uncut chip thickness of each flute versus time."""
    scale = {"ms": 1e3, "s": 1.0}[time_units]
    fig = go.Figure()
    chips = result.chip_thickness_per_flute_mm
    if chips is None and "chip_thickness_mm" in result.signals:
        chips = [result.signals["chip_thickness_mm"]]
    for j, c in enumerate(chips or []):
        k = _stride(len(c))
        t = [i * scale / result.sample_rate_hz for i in range(0, len(c), k)]
        fig.add_trace(go.Scatter(x=t, y=c[::k], mode="lines", name=f"flute {j + 1}"))
    fig.update_layout(title="Uncut chip thickness", xaxis_title=f"time [{time_units}]",
                      yaxis_title="chip thickness [mm]")
    return fig


def surface_figure(result: spec.SimulationResult) -> go.Figure:
    """Dexel map of each machined wall: material left (positive) or gouged, over feed x height."""
    s = result.surface
    if s is None:
        return go.Figure()
    # one panel per wall, labelled, on one colour scale (one colour bar, symmetric about 0)
    walls = s.walls
    fig = make_subplots(rows=max(1, len(walls)), cols=1, shared_xaxes=True, vertical_spacing=0.12,
                        subplot_titles=[f"{w.name} wall" for w in walls] or None)
    peak = max((abs(v) for w in walls for row in w.deviation_um for v in row if v is not None), default=1.0) or 1.0
    for i, w in enumerate(walls, start=1):
        fig.add_trace(go.Heatmap(x=s.x_mm, y=s.z_mm, z=w.deviation_um, coloraxis="coloraxis", name=f"{w.name} wall",
                                 hovertemplate="x %{x:.2f} mm<br>z %{y:.2f} mm<br>%{z:.2f} µm<extra>%{fullData.name}</extra>"),
                      row=i, col=1)
        fig.update_yaxes(title_text="z [mm]", row=i, col=1)
    fig.update_xaxes(title_text="x along the feed [mm]", row=max(1, len(walls)), col=1)
    fig.update_layout(title="Machined walls: material left (+) or gouged (-)",
                      coloraxis=dict(colorscale="RdBu", cmin=-peak, cmax=peak,
                                     colorbar=dict(title=dict(text="deviation [µm]"))))
    return fig


def path_figure(result: spec.SimulationResult) -> go.Figure:
    """Along a pass: each stretch's ratio criterion (chatter above 0.10) and the wall's first
    mode at the tool, over the tool's position."""
    segs = result.path_segments or []
    x = [s.position_mm[0] for s in segs]
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    ratio = [s.sims_ratio for s in segs]
    fig.add_trace(go.Scatter(x=x, y=ratio, mode="lines+markers", name="force ratio",
                             marker=dict(color=["#d62728" if s.chatter else "#2ca02c" for s in segs])),
                  secondary_y=False)
    fig.add_hline(y=0.10, line_dash="dot", annotation_text="chatter threshold 0.10")
    first = [s.workpiece_modes[0].frequency_hz if s.workpiece_modes else None for s in segs]
    fig.add_trace(go.Scatter(x=x, y=first, mode="lines", name="wall's first mode", line=dict(dash="dash")),
                  secondary_y=True)
    fig.update_xaxes(title_text="tool position x [mm] (workpiece frame)")
    fig.update_yaxes(title_text="force ratio [-]", secondary_y=False)
    fig.update_yaxes(title_text="first mode at the tool [Hz]", secondary_y=True)
    fig.update_layout(title="Along the pass: chatter indicator per update of the wall's modes")
    return fig


def path_heat_figure(result: spec.SimulationResult) -> go.Figure:
    """Along a pass with the finite-element heat field: the edge temperature K(T) uses and the
    wall's thermal displacement at the tool (normal to the wall), over the tool's position."""
    segs = [s for s in (result.path_segments or []) if s.edge_temperature_degc is not None]
    x = [s.position_mm[0] for s in segs]
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    fig.add_trace(go.Scatter(x=x, y=[s.edge_temperature_degc for s in segs], mode="lines+markers",
                             name="edge temperature", line=dict(shape="hv")), secondary_y=False)
    if any(s.thermal_displacement_um is not None for s in segs):
        fig.add_trace(go.Scatter(x=x, y=[None if s.thermal_displacement_um is None else s.thermal_displacement_um[1]
                                         for s in segs], mode="lines", name="thermal displacement y",
                                 line=dict(dash="dash", shape="hv")), secondary_y=True)
    fig.update_xaxes(title_text="tool position x [mm] (workpiece frame)")
    fig.update_yaxes(title_text="edge temperature [degC]", secondary_y=False)
    fig.update_yaxes(title_text="thermal displacement [um]", secondary_y=True)
    fig.update_layout(title="Along the pass: the wall's temperature and thermal expansion at the tool")
    return fig


def simulation_figures(result: spec.SimulationResult) -> dict[str, go.Figure]:
    """All charts of a simulation result, by name."""
    figs = {
        "force": force_figure(result),
        "spectrum": spectrum_figure(result),
        "chip_thickness": chip_figure(result),
    }
    if result.surface is not None:
        figs["surface"] = surface_figure(result)
    if result.path_segments:
        figs["path"] = path_figure(result)
        if any(s.edge_temperature_degc is not None for s in result.path_segments):
            figs["path_heat"] = path_heat_figure(result)
    return figs


def simulation_page(result: spec.SimulationResult) -> str:
    """A self-contained HTML page with every chart (plotly.js inlined once)."""
    from .page import figure_page

    title = "Simulation"
    if result.spindle_speed_rpm is not None and result.axial_depth_mm is not None:
        title += f" at {result.spindle_speed_rpm:.0f} rpm, {result.axial_depth_mm:.3g} mm"
    verdict = "stable" if result.stable else (
        "chatter" + (f" at {result.chatter_frequency_hz:.0f} Hz" if result.chatter_frequency_hz else ""))
    return figure_page(title, list(simulation_figures(result).values()), f"<p>Verdict: <b>{verdict}</b></p>")
