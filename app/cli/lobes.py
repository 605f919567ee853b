"""``millstab lobes REQUEST.json --out RESULT.json --html CHART.html``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import load_request, run_solver, write_json, write_text_atomic


def lobes_command(
    request: Path = typer.Argument(..., help="A lobe request (millstab.lobes/1), JSON."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the result JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
) -> None:
    """Stability lobe diagram: the largest chatter-free axial depth at each spindle speed."""
    from solver import spec
    from solver.api import solve_lobes

    req = load_request(request, spec.LobeRequest)
    result = run_solver(solve_lobes, req, label="lobes")
    for warning in result.warnings:
        typer.echo(f"warning: {warning}", err=True)
    write_json(result, out)
    if html is not None:
        from ..charts.lobes import lobe_figure

        fig = lobe_figure(result)
        write_text_atomic(html, fig.to_html(include_plotlyjs=True, full_html=True))


def register(cli: typer.Typer) -> None:
    cli.command("lobes")(lobes_command)
