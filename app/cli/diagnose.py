"""``millstab diagnose CAMPAIGN``: where recordings and the nominal model differ, and why."""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Optional

import typer

from .common import EXIT_INVALID, emit, fail, run_solver, write_text_atomic
from .remote import run_remote_on_campaign, server_option


def _cli_workers() -> int:
    """Processes for the cut simulations: one per core, at most four."""
    import os

    return max(1, min(os.cpu_count() or 1, 4))


def diagnose_command(
    campaign: Path = typer.Argument(..., help="A campaign folder or .zip (millstab.campaign/1)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the report JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    margin: float = typer.Option(
        0.1, "--margin",
        help="Label margin s: P(chatter) = logistic(ln(a/a_lim)/s), a relative depth in (0, 2].",
    ),
    server: Optional[str] = server_option(),
) -> None:
    """Diagnosis: compare every cut with the nominal model, locate the mismatches, fit the candidate
    effects (workpiece mode, temperature softening, ...), select by BIC and cross-validation, and
    report the corrected model."""
    from solver.diagnose import diagnose
    from worker.execute import local_provenance
    from .identify import _load

    if not (0 < margin <= 2):
        fail(f"--margin: got {margin}, expected a relative depth in (0, 2]", EXIT_INVALID)
    data = _load(campaign)
    if server:
        from solver.diagnose.report import DiagnosisReport, LABEL_MARGIN

        if margin != LABEL_MARGIN:
            fail(f"--margin: the service diagnoses with the default margin {LABEL_MARGIN}; run without "
                 "--server for another", EXIT_INVALID)
        report = DiagnosisReport.model_validate(run_remote_on_campaign(server, "diagnose", campaign, "diagnose"))
    else:
        t0 = time.perf_counter()
        report = run_solver(partial(diagnose, margin=margin, workers=_cli_workers()), data, label="diagnose")
        report = local_provenance("diagnose", report, campaign, time.perf_counter() - t0)
    emit("diagnose", report, out)
    if html is not None:
        from ..charts.diagnose import diagnosis_page

        write_text_atomic(html, diagnosis_page(report, data.campaign.title or "diagnosis"))


def register(cli: typer.Typer) -> None:
    cli.command("diagnose")(diagnose_command)
