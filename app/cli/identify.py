"""``millstab identify CAMPAIGN`` and ``millstab campaign check CAMPAIGN``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from .common import EXIT_INVALID, emit, fail, run_solver, write_text_atomic
from .remote import run_remote_on_campaign, server_option

campaign_app = typer.Typer(help="Campaign folders and zips.", no_args_is_help=True)


def _load(path: Path):
    from solver.io import CampaignError, read_campaign

    try:
        return read_campaign(path)
    except CampaignError as exc:
        typer.echo(f"error: {path}: {len(exc.problems)} problem(s) found:", err=True)
        for p in exc.problems:
            typer.echo(f"  {p}", err=True)
        raise typer.Exit(EXIT_INVALID) from None


@campaign_app.command("check")
def check_command(
    campaign: Path = typer.Argument(..., help="A campaign folder or .zip (millstab.campaign/1)."),
) -> None:
    """Validate a campaign: print a summary (exit 0) or every problem found (exit 2)."""
    from solver.io import summarize

    data = _load(campaign)
    for line in summarize(data).lines():
        typer.echo(line)


#: --lobe-method choices: the stability methods, "auto", and "none" for no predicted boundary
LOBE_METHODS = ("zoa", "multifrequency", "sdm", "fdm", "krylov", "auto", "none")


def identify_command(
    campaign: Path = typer.Argument(..., help="A campaign folder or .zip (millstab.campaign/1)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the report JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    lobe_method: str = typer.Option(
        "zoa", "--lobe-method",
        help="Method of the predicted stability boundary over the campaign's speeds: "
        + ", ".join(LOBE_METHODS) + " (none: no prediction).",
    ),
    server: Optional[str] = server_option(),
) -> None:
    """Identification: machine modes from FRFs, cutting coefficients, chatter labels of the cuts,
    and the stability boundary the identified model predicts, with the cuts overlaid."""
    from functools import partial

    from solver.identify.report import solve_identification
    from worker.execute import local_provenance

    if lobe_method not in LOBE_METHODS:
        fail(f"--lobe-method: got {lobe_method!r}, expected one of {', '.join(LOBE_METHODS)}", EXIT_INVALID)
    data = _load(campaign)
    if server:
        if lobe_method != "zoa":
            fail("--lobe-method: the service predicts the boundary with zoa; run without --server "
                 f"for {lobe_method}", EXIT_INVALID)
        from solver.identify.report import IdentificationReport

        report = IdentificationReport.model_validate(run_remote_on_campaign(server, "identify", campaign, "identify"))
    else:
        solve = partial(solve_identification, lobe_method=None if lobe_method == "none" else lobe_method)
        t0 = time.perf_counter()
        report = run_solver(solve, data, label="identify")
        report = local_provenance("identify", report, campaign, time.perf_counter() - t0)
    emit("identify", report, out)
    if html is not None:
        from ..charts.identify import identification_page

        write_text_atomic(html, identification_page(report, data))


def register(cli: typer.Typer) -> None:
    cli.command("identify")(identify_command)
    cli.add_typer(campaign_app, name="campaign")
