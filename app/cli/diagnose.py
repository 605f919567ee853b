"""``millstab diagnose CAMPAIGN``: where recordings and the nominal model differ, and why."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Optional

import typer

from .common import EXIT_INVALID, fail, run_solver, write_json, write_text_atomic


def diagnose_command(
    campaign: Path = typer.Argument(..., help="A campaign folder or .zip (millstab.campaign/1)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the report JSON here (default stdout)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained Plotly page here."),
    margin: float = typer.Option(
        0.1, "--margin",
        help="Label margin s: P(chatter) = logistic(ln(a/a_lim)/s), a relative depth in (0, 2].",
    ),
) -> None:
    """Diagnosis: compare every cut with the nominal model, locate the mismatches, fit the candidate
    effects (workpiece mode, temperature softening, ...), select by BIC and cross-validation, and
    report the corrected model."""
    from solver.diagnose import diagnose
    from .identify import _load

    if not (0 < margin <= 2):
        fail(f"--margin: got {margin}, expected a relative depth in (0, 2]", EXIT_INVALID)
    data = _load(campaign)
    import os

    workers = max(1, min(os.cpu_count() or 1, 4))
    report = run_solver(partial(diagnose, margin=margin, workers=workers), data, label="diagnose")
    write_json(report, out)
    if html is not None:
        from ..charts.diagnose import diagnosis_page

        write_text_atomic(html, diagnosis_page(report, data.campaign.title or "diagnosis"))


def register(cli: typer.Typer) -> None:
    cli.command("diagnose")(diagnose_command)
