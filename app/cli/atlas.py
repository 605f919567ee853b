"""``millstab atlas REQUEST.json --out RESULT.json --html CHART.html [--server URL]``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import emit, load_request, run_solver, write_text_atomic
from .remote import run_remote, server_option


def atlas_command(
    request: Path = typer.Argument(..., metavar="REQUEST.json",
                                   help="An atlas request (millstab.atlas/1), JSON."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the result JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    server: Optional[str] = server_option(),
) -> None:
    """Stability atlas: the lobes at every station of a tool path, as the part thins."""
    from solver.atlas.core import solve_atlas
    from solver.atlas.spec import AtlasRequest, AtlasResult

    req = load_request(request, AtlasRequest)
    if server:
        result = AtlasResult.model_validate(run_remote(server, "atlas", req.model_dump(mode="json"), "atlas"))
    else:
        result = run_solver(solve_atlas, req, label="atlas")
    for st in result.stations:
        for warning in st.lobes.warnings:
            typer.echo(f"warning: pass {st.pass_} station {st.index}: {warning}", err=True)
    emit("atlas", result, out)
    if html is not None:
        from ..charts.atlas import atlas_figure
        from ..charts.page import figure_page

        write_text_atomic(html, figure_page("Stability atlas", [atlas_figure(result)]))


def register(cli: typer.Typer) -> None:
    cli.command("atlas")(atlas_command)
