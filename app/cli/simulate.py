"""``millstab simulate REQUEST.json --out RESULT.json --html CHART.html``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import emit, load_request, run_solver, write_text_atomic
from .remote import run_remote, server_option


def simulate_command(
    request: Path = typer.Argument(..., metavar="REQUEST.json",
                                   help="A simulation request (millstab.simulate/1), JSON."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the result JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    server: Optional[str] = server_option(),
) -> None:
    """Time-domain simulation of one cut: forces, vibration, chip, surface and chatter indicators."""
    from solver import spec
    from solver.api import solve_simulation

    req = load_request(request, spec.SimulationRequest)
    if server:
        result = spec.SimulationResult.model_validate(
            run_remote(server, "simulate", req.model_dump(mode="json"), "simulate"))
    else:
        result = run_solver(solve_simulation, req, label="simulate")
    if result.note:
        typer.echo(f"note: {result.note}", err=True)
    emit("simulate", result, out)
    if html is not None:
        from ..charts.simulate import simulation_page

        write_text_atomic(html, simulation_page(result))


def register(cli: typer.Typer) -> None:
    cli.command("simulate")(simulate_command)
