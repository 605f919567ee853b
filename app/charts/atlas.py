"""The atlas chart: the stability limit over path position and spindle speed, with the planned
depth marked, and per station the lowest workpiece frequency."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from solver.atlas.spec import AtlasResult


def _path_positions(result: AtlasResult) -> np.ndarray:
    """Distance travelled along the whole path at each station [mm]."""
    pts = np.array([s.position_mm for s in result.stations], dtype=float)
    if len(pts) == 0:
        return np.zeros(0)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def atlas_figure(result: AtlasResult) -> go.Figure:
    """Heat map of the limit [mm] over spindle speed (x) and path position (y).

    A limit beyond the searched depth is shown at ``max_axial_depth_mm``. The contour where the
    limit equals the station's planned depth separates the stable cells (right of the planned
    depth) from those that chatter, which are also crossed out; a marker on each pass shows its
    best speed. A second panel gives the lowest workpiece frequency along the path.
    """
    speeds = np.asarray(result.spindle_speed_rpm, dtype=float)
    path = _path_positions(result)
    limit = np.array([[result.max_axial_depth_mm if b.axial_depth_limit_mm is None else b.axial_depth_limit_mm
                       for b in s.lobes.boundary] for s in result.stations], dtype=float).reshape(len(path), speeds.size)
    planned = np.array([s.planned_depth_mm for s in result.stations], dtype=float)
    labels = [f"pass {s.pass_} station {s.index}, x = {s.position_mm[0]:.1f} mm, wall "
              f"{'' if s.wall_thickness_mm is None else f'{s.wall_thickness_mm:.2f} mm'}" for s in result.stations]
    fig = make_subplots(rows=1, cols=2, column_widths=[0.78, 0.22], shared_yaxes=True, horizontal_spacing=0.03,
                        subplot_titles=("Stability limit [mm]", "Lowest workpiece mode [Hz]"))
    fig.add_trace(go.Heatmap(
        x=speeds, y=path, z=limit, colorscale="Viridis",
        colorbar=dict(title="limit [mm]", x=1.02, xanchor="left"),  # right of both panels
        customdata=np.array(labels)[:, None].repeat(speeds.size, axis=1),
        hovertemplate="%{x:.0f} rpm<br>%{customdata}<br>limit %{z:.3g} mm<extra></extra>", name="limit",
    ), row=1, col=1)
    fig.add_trace(go.Contour(
        x=speeds, y=path, z=limit - planned[:, None], contours=dict(start=0, end=0, size=1, coloring="none"),
        line=dict(color="white", width=3), showscale=False, name="limit = planned depth", hoverinfo="skip",
        showlegend=True,
    ), row=1, col=1)
    sy, sx = np.nonzero(limit <= planned[:, None])
    fig.add_trace(go.Scatter(
        x=speeds[sx], y=path[sy], mode="markers", marker=dict(symbol="x-thin", size=6, color="#d62728",
                                                              line=dict(width=1, color="#d62728")),
        name="chatters at the planned depth", hoverinfo="skip",
    ), row=1, col=1)
    for p in result.passes:
        rows = [k for k, s in enumerate(result.stations) if s.pass_ == p.pass_]
        fig.add_trace(go.Scatter(
            x=[p.best_speed_rpm] * len(rows), y=path[rows], mode="lines",
            line=dict(color="#ff7f0e", width=2, dash="dash"), name=f"pass {p.pass_}: best {p.best_speed_rpm:.0f} rpm "
            f"(margin {p.margin:.2f})",
        ), row=1, col=1)
    first = [s.workpiece_modes[0].frequency_hz if s.workpiece_modes else None for s in result.stations]
    fig.add_trace(go.Scatter(x=first, y=path, mode="lines+markers", name="lowest workpiece mode",
                             text=labels, hovertemplate="%{x:.0f} Hz<br>%{text}<extra></extra>"), row=1, col=2)
    fig.update_xaxes(title_text="spindle speed [rpm]", row=1, col=1)
    fig.update_xaxes(title_text="frequency [Hz]", row=1, col=2)
    fig.update_yaxes(title_text="position along the path [mm]", row=1, col=1)
    fig.update_layout(title="Stability atlas along the tool path", legend=dict(orientation="h", y=-0.15),
                      template="plotly_white")
    return fig
