"""``millstab lobes REQUEST.json --out RESULT.json --html CHART.html``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import emit, load_request, run_solver, write_text_atomic
from .remote import run_remote, server_option


def lobes_command(
    request: Path = typer.Argument(..., metavar="REQUEST.json", help="A lobe request (millstab.lobes/1), JSON."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the result JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    server: Optional[str] = server_option(),
) -> None:
    """Stability lobe diagram: the largest chatter-free axial depth at each spindle speed."""
    from solver import spec
    from solver.api import solve_lobes

    req = load_request(request, spec.LobeRequest)
    if server:
        result = spec.LobeResult.model_validate(run_remote(server, "lobes", req.model_dump(mode="json"), "lobes"))
    else:
        result = run_solver(solve_lobes, req, label="lobes")
    for warning in result.warnings:
        typer.echo(f"warning: {warning}", err=True)
    emit("lobes", result, out)
    if html is not None:
        from ..charts.lobes import lobe_figure
        from ..charts.page import figure_page

        write_text_atomic(html, figure_page("Stability lobes", [lobe_figure(result)]))


def register(cli: typer.Typer) -> None:
    cli.command("lobes")(lobes_command)
