"""``millstab check REQUEST.json --min-margin 1.2 [--server URL]``: a gate for CI pipelines.

A planned cut passes when its axial depth, times the margin, is still below the stability limit
at its speed: ``limit / depth >= min_margin``. The plan is read from a request:

- a simulation request (``millstab.simulate/1``): the one cut it simulates;
- a lobe request (``millstab.lobes/1``) with ``--axial-depth-mm``: that depth at every speed of
  the request;
- an atlas request (``millstab.atlas/1``): every station of its tool path at its pass's planned
  depth, at ``--spindle-speed-rpm`` or else at the pass's best speed of the atlas (the speed a
  planner would pick from it).

Each becomes a list of :class:`Station` (a cut and the stability limit found there), the verdict
of every station is printed, and the command exits 0 when all pass, 1 when one does not, 2 for
an invalid request: :func:`gate` and :func:`print_verdicts` do not care where the stations come
from.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import typer

from .common import EXIT_FAILURE, EXIT_INVALID, fail, format_validation_error, run_solver, write_text_atomic
from .remote import run_remote, server_option

#: the stability methods check may use (those of a lobe request)
METHODS = ("auto", "zoa", "multifrequency", "sdm", "fdm", "krylov")


@dataclass(frozen=True)
class Station:
    """One planned cut and the stability limit at its speed.

    Parameters
    ----------
    name : str
        What the cut is (``"16400 rpm"``, an atlas station's label, ...).
    spindle_speed_rpm, axial_depth_mm : float
        The planned cut.
    limit_mm : float or None
        Smallest unstable axial depth at that speed; None where stable up to ``searched_mm``.
    searched_mm : float
        The largest depth the stability computation looked at.
    """

    name: str
    spindle_speed_rpm: float
    axial_depth_mm: float
    limit_mm: float | None
    searched_mm: float

    @property
    def margin(self) -> float:
        """``limit / depth``, a lower bound (``searched / depth``) where no limit was found."""
        return (self.searched_mm if self.limit_mm is None else self.limit_mm) / self.axial_depth_mm


@dataclass(frozen=True)
class Verdict:
    station: Station
    margin: float
    passed: bool
    reason: str


def gate(stations: list[Station], min_margin: float) -> list[Verdict]:
    """The verdict of every station for ``min_margin``."""
    out = []
    for s in stations:
        m = s.margin
        if s.limit_mm is None:
            passed = m >= min_margin
            reason = (f"stable up to the {s.searched_mm:.4g} mm searched (margin at least {m:.3g})" if passed else
                      f"stable up to the {s.searched_mm:.4g} mm searched, which is a margin of only {m:.3g}: "
                      "search deeper (max_axial_depth_mm)")
        else:
            passed = m >= min_margin
            reason = f"limit {s.limit_mm:.4g} mm, margin {m:.3f} {'>=' if passed else '<'} {min_margin:g}"
        out.append(Verdict(s, m, passed, reason))
    return out


def stations_from_lobes(result: dict, depth_mm: float, searched_mm: float) -> list[Station]:
    """A lobe result's boundary as stations at the planned ``depth_mm``."""
    return [Station(f"{p['spindle_speed_rpm']:g} rpm", p["spindle_speed_rpm"], depth_mm,
                    p["axial_depth_limit_mm"], searched_mm) for p in result["boundary"]]


def stations_from_atlas(result: dict, speed_rpm: float | None = None) -> list[Station]:
    """An atlas result's stations at their pass's planned depth, each at the speed of its lobes
    nearest ``speed_rpm`` (None: its pass's ``best_speed_rpm``)."""
    best = {p["pass"]: p["best_speed_rpm"] for p in result["passes"]}
    out = []
    for st in result["stations"]:
        target = best[st["pass"]] if speed_rpm is None else speed_rpm
        point = min(st["lobes"]["boundary"], key=lambda b: abs(b["spindle_speed_rpm"] - target))
        x, y = st["position_mm"][:2]
        out.append(Station(f"pass {st['pass']} station {st['index']} (x {x:g}, y {y:g} mm) at "
                           f"{point['spindle_speed_rpm']:g} rpm", point["spindle_speed_rpm"],
                           st["planned_depth_mm"], point["axial_depth_limit_mm"], result["max_axial_depth_mm"]))
    return out


def _lobe_request_for(data: dict, method: str, margin: float) -> dict:
    """The lobe request at the one speed of a simulation request, searched beyond the margin."""
    depth = float(data["axial_depth_mm"])
    return {
        "system": data["system"],
        "operation": data["operation"],
        "spindle_speed_rpm": {"start": data["spindle_speed_rpm"], "stop": data["spindle_speed_rpm"], "count": 1},
        "max_axial_depth_mm": min(1000.0, 2.0 * margin * depth),
        "method": method,
    }


def _solve(lobe_request: dict, server: str | None) -> dict:
    from pydantic import ValidationError

    from solver import spec
    from solver.api import solve_lobes

    try:
        req = spec.LobeRequest.model_validate(lobe_request)
    except ValidationError as exc:
        fail(format_validation_error(exc), EXIT_INVALID)
    if server:
        return run_remote(server, "lobes", req.model_dump(mode="json"), "check")
    return json.loads(run_solver(solve_lobes, req, label="check").model_dump_json())


def _is_atlas(data: dict) -> bool:
    return data.get("format") == "millstab.atlas/1" or (
        "toolpath" in data and isinstance(data.get("spindle_speed_rpm"), dict))


def _atlas_stations(data: dict, path: Path, depth_mm: float | None, speed_rpm: float | None, method: str,
                    server: str | None) -> list[Station]:
    from pydantic import ValidationError

    from solver.atlas.spec import AtlasRequest

    if depth_mm is not None:
        fail("--axial-depth-mm: an atlas request plans the depth of each pass (toolpath.passes[].axial_depth_mm)",
             EXIT_INVALID)
    req = dict(data)
    if method != "auto":
        req["method"] = method
    if speed_rpm is not None:  # the planned speed only: the atlas at that one speed
        req["spindle_speed_rpm"] = {"start": speed_rpm, "stop": speed_rpm, "count": 1}
    try:
        atlas = AtlasRequest.model_validate(req)
    except ValidationError as exc:
        fail(f"{path} is not a valid AtlasRequest:\n{format_validation_error(exc)}", EXIT_INVALID)
    if server:
        result = run_remote(server, "atlas", atlas.model_dump(mode="json"), "check")
    else:
        from solver.atlas.core import solve_atlas

        result = json.loads(run_solver(solve_atlas, atlas, label="check").model_dump_json())
    return stations_from_atlas(result, speed_rpm)


def plan_stations(data: dict, path: Path, depth_mm: float | None, method: str, margin: float,
                  server: str | None, speed_rpm: float | None = None) -> list[Station]:
    """The stations of a request document (see the module docstring)."""
    from pydantic import ValidationError

    from solver import spec

    if _is_atlas(data):
        return _atlas_stations(data, path, depth_mm, speed_rpm, method, server)
    if speed_rpm is not None:
        fail("--spindle-speed-rpm: only an atlas request takes the planned speed from the command line; "
             "a simulation request plans its own (spindle_speed_rpm), a lobe request is checked at each "
             "of its speeds", EXIT_INVALID)
    if isinstance(data.get("spindle_speed_rpm"), dict):  # a lobe request
        try:
            spec.LobeRequest.model_validate(data)
        except ValidationError as exc:
            fail(f"{path} is not a valid LobeRequest:\n{format_validation_error(exc)}", EXIT_INVALID)
        if depth_mm is None:
            fail(f"{path} is a lobe request: give the planned depth with --axial-depth-mm", EXIT_INVALID)
        req = dict(data)
        if method != "auto":
            req["method"] = method
        result = _solve(req, server)
        return stations_from_lobes(result, depth_mm, float(data.get("max_axial_depth_mm", 10.0)))
    try:
        sim = spec.SimulationRequest.model_validate(data)
    except ValidationError as exc:
        fail(f"{path} is neither a lobe request nor a valid SimulationRequest:\n{format_validation_error(exc)}",
             EXIT_INVALID)
    if depth_mm is not None:
        fail("--axial-depth-mm: a simulation request plans its own depth (axial_depth_mm)", EXIT_INVALID)
    if sim.toolpath is not None:
        # its workpiece changes along the pass: one lobe request at one state would not check it
        fail("toolpath: a simulation along a pass has no single set of modes to check; run "
             "`millstab atlas` on its wall and passes (docs/spec/atlas.md) instead", EXIT_INVALID)
    lobe_request = _lobe_request_for(sim.model_dump(mode="json"), method, margin)
    result = _solve(lobe_request, server)
    return stations_from_lobes(result, sim.axial_depth_mm, lobe_request["max_axial_depth_mm"])


def print_verdicts(verdicts: list[Verdict], min_margin: float) -> bool:
    """One line per station on stdout, the overall verdict on stderr; True when all pass."""
    for v in verdicts:
        s = v.station
        typer.echo(f"{'PASS' if v.passed else 'FAIL'}  {s.name}, {s.axial_depth_mm:g} mm deep: {v.reason}")
    failed = [v for v in verdicts if not v.passed]
    if failed:
        worst = min(failed, key=lambda v: v.margin)
        typer.echo(f"check: {len(failed)} of {len(verdicts)} planned cuts are not stable with margin "
                   f"{min_margin:g} (worst {worst.station.name}: {worst.margin:.3f})", err=True)
    else:
        typer.echo(f"check: all {len(verdicts)} planned cuts are stable with margin {min_margin:g}", err=True)
    return not failed


def check_command(
    request: Path = typer.Argument(..., metavar="REQUEST.json",
                                   help="The plan: a simulation request, a lobe request with "
                                        "--axial-depth-mm, or an atlas request."),
    min_margin: float = typer.Option(
        1.0, "--min-margin", help="Least ratio of the stability limit to the planned depth (e.g. 1.2)."),
    axial_depth_mm: Optional[float] = typer.Option(
        None, "--axial-depth-mm", help="Lobe request: the planned depth, checked at each of its speeds [mm]."),
    spindle_speed_rpm: Optional[float] = typer.Option(
        None, "--spindle-speed-rpm", help="Atlas request: the planned speed of every pass (default: each "
        "pass's best speed of the atlas) [rpm]."),
    method: str = typer.Option("auto", "--method", help="Stability method: " + ", ".join(METHODS) + "."),
    out: Optional[Path] = typer.Option(None, "--out", help="Also write the verdicts as JSON here."),
    server: Optional[str] = server_option(),
) -> None:
    """Gate a planned cut for a CI pipeline: exit 0 when it is stable with --min-margin, 1 when it
    is not, 2 for an invalid request."""
    if not (1.0 <= min_margin <= 100.0):
        fail(f"--min-margin: got {min_margin}, expected a ratio from 1 to 100", EXIT_INVALID)
    if axial_depth_mm is not None and not (0 < axial_depth_mm <= 1000):
        fail(f"--axial-depth-mm: got {axial_depth_mm}, expected a depth in (0, 1000] mm", EXIT_INVALID)
    if spindle_speed_rpm is not None and not (0 < spindle_speed_rpm <= 500000):
        fail(f"--spindle-speed-rpm: got {spindle_speed_rpm}, expected a speed in (0, 500000] rpm", EXIT_INVALID)
    if method not in METHODS:
        fail(f"--method: got {method!r}, expected one of {', '.join(METHODS)}", EXIT_INVALID)
    try:
        data = json.loads(Path(request).read_text(encoding="utf-8"))
    except OSError as exc:
        fail(f"{request}: cannot read ({exc.strerror or exc})", EXIT_INVALID)
    except json.JSONDecodeError as exc:
        fail(f"{request}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", EXIT_INVALID)
    if not isinstance(data, dict):
        fail(f"{request}: expected a JSON object (a lobe, simulation or atlas request)", EXIT_INVALID)
    stations = plan_stations(data, request, axial_depth_mm, method, min_margin, server, spindle_speed_rpm)
    verdicts = gate(stations, min_margin)
    ok = print_verdicts(verdicts, min_margin)
    if out is not None:
        doc = {"format": "millstab.check/1", "min_margin": min_margin, "passed": ok,
               "stations": [{**asdict(v.station), "margin": v.margin, "passed": v.passed, "reason": v.reason}
                            for v in verdicts]}
        write_text_atomic(out, json.dumps(doc, indent=1) + "\n")
    if not ok:
        raise typer.Exit(EXIT_FAILURE)


def register(cli: typer.Typer) -> None:
    cli.command("check")(check_command)
