"""Concealed-effect benchmark of the diagnosis: campaigns recorded from the time-domain simulator.

Generates ``--n`` campaigns (default 8, one per effect of
:data:`solver.diagnose.synthetic.EFFECTS`, seeded by ``--seed``) of the kind a shop records:
49 cuts of 0.2 s at 50 kHz on a block and a tall bar, at 25, 50 and 100 degC, in a low and a high
speed band, each simulated with ``millstab simulate``'s time-domain model and recorded through a
dynamometer chain; one effect or none concealed in each. Every campaign is diagnosed as a user
would, with ``millstab diagnose`` (or in this process with ``--in-process``), and scored against
its truth file:

- the confusion matrix (rows truth, columns top-1 effect), top-1, false discoveries on ``none``;
- the errors of the recovered parameters (under the names of the truth files);
- label accuracy and force NRMSE before and after the correction, as the reports give them;
- generation and diagnosis time per campaign, against the baseline of one plain simulation of
  one of the campaigns' cuts measured in the same run.

``--out DIR`` keeps the campaigns (``DIR/<id>/`` beside ``DIR/<id>.truth.json``) and the
reports; the set can be re-scored there with the same truth format as the development set.
``--dev`` also scores the development set ``../shared/data/concealed-dev`` (relative to the
repository; ``--dev-dir`` for another folder) with its ``../../tools/score_diagnosis.py``
when both are present.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/diagnose.py [--n 8] [--seed 0] [--out DIR]
        [--workers 2] [--in-process] [--dev] [--generate-only]

Timings are wall-clock on a shared machine; they are noisy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from solver import spec  # noqa: E402
from solver.diagnose.synthetic import EFFECTS, benchmark_set, draw_campaign, simulate_shop_campaign, \
    write_generated  # noqa: E402
from solver.simulate import simulate_cut  # noqa: E402

#: the development set, relative to the repository (its scorer is ../../tools/score_diagnosis.py from it)
DEV_DIR = ROOT / ".." / "shared" / "data" / "concealed-dev"
CLI = f"{shlex.quote(sys.executable)} -m app.cli.main diagnose {{campaign}} --out {{report}}"

#: parameters compared per effect: name -> kind of error ("rel", "abs", "log10", "angle")
PARAMETERS = {
    "workpiece_mode": {"frequency_hz": "rel", "stiffness_n_per_m": "rel", "damping_ratio": "rel"},
    "temperature_softening": {"exponent_b": "abs"},
    "process_damping": {"coefficient_n_per_m": "log10"},
    "runout": {"runout_um": "abs"},
    "sensor_dynamics": {"frequency_hz": "rel", "damping_ratio": "rel"},
    "edge_forces": {"kte_n_per_mm": "abs", "kre_n_per_mm": "abs"},
    "cross_coupling": {"rotation_deg": "angle"},
}


def top1(report: dict) -> str:
    """The report's answer: its first selected effect, "none" when it selects none."""
    sel = [s for s in report.get("selected") or [] if isinstance(s, str)]
    if "none" in sel or (not sel and report.get("mismatch_found") is False):
        return "none"
    if sel:
        return sel[0]
    hyps = [h for h in report.get("hypotheses") or [] if h.get("effect")]
    return min(hyps, key=lambda h: h.get("delta_bic", math.inf))["effect"] if hyps else "none"


def parameter_errors(effect: str, truth: dict, report: dict) -> list[tuple[str, float, float, float, str]]:
    """(name, truth, recovered, error, kind) of the effect's parameters the report gives."""
    hyp = next((h for h in report.get("hypotheses") or [] if h.get("effect") == effect), None)
    got = {} if hyp is None else hyp.get("parameters") or {}
    rows = []
    for name, kind in PARAMETERS.get(effect, {}).items():
        t, g = truth.get(name), got.get(name)
        if not isinstance(t, (int, float)) or not isinstance(g, (int, float)) or not math.isfinite(g):
            continue
        if kind == "rel":
            e = (g - t) / t
        elif kind == "log10":
            e = math.log10(g / t) if g > 0 else math.inf
        elif kind == "angle":  # the sign is not observable from xx and yy FRFs alone
            e = min(abs(g - t), abs(abs(g) - abs(t)))
        else:
            e = g - t
        rows.append((name, float(t), float(g), float(e), kind))
    return rows


def diagnose_campaign(path: Path, report_path: Path, in_process: bool, timeout: float) -> tuple[dict | None, str]:
    """Diagnose one campaign; the report (or None) and an error message."""
    if in_process:
        from solver.diagnose import diagnose
        from solver.io import read_campaign

        try:
            rep = diagnose(read_campaign(path)).model_dump(mode="json")
        except Exception as exc:  # a failed diagnosis is a wrong answer of the benchmark, reported
            return None, f"{type(exc).__name__}: {exc}"
        report_path.write_text(json.dumps(rep, indent=1))
        return rep, ""
    args = [a.format(campaign=str(path), report=str(report_path)) for a in shlex.split(CLI)]
    try:
        p = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, f"timeout after {timeout:.0f} s"
    if p.returncode != 0:
        return None, f"exit {p.returncode}: {p.stderr.strip()[-300:]}"
    return json.loads(report_path.read_text()), ""


def plain_simulation_time(drawn) -> float:
    """Wall time of one plain simulation: the campaign's middle cut, 0.2 s at 50 kHz, no chain."""
    cut = drawn.cuts[len(drawn.cuts) // 2]
    op = {**drawn.operation, "feed_per_tooth_mm": cut.feed_per_tooth_mm}
    si = spec.system_to_si(spec.System.model_validate(drawn.truth_systems[cut.workpiece]),
                           spec.Operation.model_validate(op))
    revs = max(2, math.ceil(0.2 * cut.spindle_speed_rpm / 60))
    run = lambda: simulate_cut(si, cut.spindle_speed_rpm * 2 * np.pi / 60, cut.axial_depth_mm * 1e-3,  # noqa: E731
                               revolutions=revs, sample_rate=50_000.0, surface="angular")
    run()  # numba compilation
    times = []
    for _ in range(3):
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def print_scores(rows: list[dict]) -> None:
    cols = list(EFFECTS) + sorted({r["predicted"] for r in rows} - set(EFFECTS) - {"FAIL"}) + ["FAIL"]
    print("\nconfusion matrix (rows = truth, columns = top-1 predicted)")
    print(" " * 23 + " ".join(f"{c[:9]:>9s}" for c in cols))
    for t in [e for e in EFFECTS if any(r["truth"] == e for r in rows)]:
        print(f"{t:22s} " + " ".join(
            f"{sum(r['truth'] == t and r['predicted'] == c for r in rows):9d}" for c in cols))
    n = len(rows)
    right = sum(r["predicted"] == r["truth"] for r in rows)
    extra = sum(max(0, len([s for s in r["selected"] if s not in ("none", r["truth"])])
                    - (r["predicted"] != r["truth"])) for r in rows)
    nn = [r for r in rows if r["truth"] == "none"]
    fd = [r for r in nn if r["predicted"] != "none"]
    print(f"\ntop-1: {right}/{n}   false discoveries on none: {len(fd)}/{len(nn)}"
          + (f" ({', '.join(r['predicted'] for r in fd)})" if fd else "")
          + f"   extra effects selected: {extra}")
    print("\nparameter errors (campaigns whose effect was selected):")
    any_p = False
    for r in rows:
        for name, t, g, e, kind in r.get("param_errors", []):
            any_p = True
            print(f"  {r['truth']:22s} {name:20s} truth {t:10.4g}  recovered {g:10.4g}  error {e:+.3g} ({kind})")
    if not any_p:
        print("  (none comparable)")
    print("\nfit before -> after (label accuracy, on held-out cuts, force NRMSE):")
    held = []
    for r in rows:
        fit = r.get("fit") or {}
        b, a = fit.get("before") or {}, fit.get("after") or {}
        fmt = lambda x: "  n/a" if not isinstance(x, (int, float)) else f"{x:5.3f}"  # noqa: E731
        if isinstance(a.get("label_accuracy_held_out"), (int, float)):
            held.append(a["label_accuracy_held_out"])
        print(f"  {r['campaign_id']} {r['truth']:22s} labels {fmt(b.get('label_accuracy'))} -> "
              f"{fmt(a.get('label_accuracy'))} (held out {fmt(a.get('label_accuracy_held_out'))})   "
              f"force {fmt(b.get('force_nrmse'))} -> {fmt(a.get('force_nrmse'))}")
    if held:
        print(f"held-out label accuracy after correction >= 0.95 on {sum(h >= 0.95 for h in held)}/{len(held)} "
              f"campaigns (mean {np.mean(held):.3f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=len(EFFECTS), help="campaigns (effects in turn)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="keep campaigns, truth files and reports here")
    ap.add_argument("--workers", type=int, default=2, help="processes simulating the cuts of a campaign")
    ap.add_argument("--in-process", action="store_true", help="call solver.diagnose.diagnose, not the CLI")
    ap.add_argument("--generate-only", action="store_true", help="generate and time the campaigns only")
    ap.add_argument("--timeout", type=float, default=900.0, help="per diagnosis [s]")
    ap.add_argument("--dev", action="store_true", help="also score the development set (score_diagnosis.py)")
    ap.add_argument("--dev-dir", type=Path, default=DEV_DIR, help="the development set (default ../shared/...)")
    a = ap.parse_args(argv)
    out = a.out or Path(tempfile.mkdtemp(prefix="millstab_diag_bench_"))
    out.mkdir(parents=True, exist_ok=True)
    reports = out / "reports"
    reports.mkdir(exist_ok=True)

    plan = benchmark_set(a.n, a.seed)
    t_sim = plain_simulation_time(draw_campaign(*plan[0]))
    print(f"baseline: one plain simulation (0.2 s record at 50 kHz) {t_sim * 1e3:8.1f} ms")
    print(f"campaigns in {out}")
    rows = []
    for effect, seed, index in plan:
        t0 = time.perf_counter()
        gen = simulate_shop_campaign(draw_campaign(effect, seed, index), workers=a.workers)
        path, _ = write_generated(gen, out)
        t_gen = time.perf_counter() - t0
        cid, vis = gen.truth["campaign_id"], gen.truth["visibility"]
        line = (f"{cid} {effect:22s} {len(gen.truth['cuts'])} cuts  generated {t_gen:6.1f} s "
                f"({t_gen / t_sim:5.0f} x one simulation); labels off the nominal zero-order prediction: "
                f"{vis['labels_differing_from_nominal_prediction']}")
        row = {"campaign_id": cid, "truth": effect, "t_gen": t_gen, "selected": [], "predicted": "FAIL"}
        if not a.generate_only:
            t1 = time.perf_counter()
            rep, err = diagnose_campaign(path, reports / f"{cid}.diagnosis.json", a.in_process, a.timeout)
            row["t_diag"] = time.perf_counter() - t1
            if rep is not None:
                row.update(predicted=top1(rep), selected=list(rep.get("selected") or []), fit=rep.get("fit"))
                if effect in row["selected"] or row["predicted"] == effect:
                    row["param_errors"] = parameter_errors(effect, gen.truth["parameters"], rep)
            line += (f"\n    -> {row['predicted']:22s} selected {row['selected']}  diagnosed {row['t_diag']:6.1f} s "
                     f"({row['t_diag'] / t_sim:6.0f} x one simulation)" + (f"  [{err}]" if err else ""))
        print(line, flush=True)
        rows.append(row)
    gens = [r["t_gen"] for r in rows]
    print(f"\ngeneration: median {np.median(gens):.1f} s per campaign, {a.workers} worker(s) "
          f"({np.median(gens) / t_sim:.0f} x one plain simulation)")
    if not a.generate_only:
        print_scores(rows)
        diag = [r["t_diag"] for r in rows]
        print(f"\ndiagnosis: median {np.median(diag):.1f} s, max {max(diag):.1f} s per campaign "
              f"({np.median(diag) / t_sim:.0f} x one plain simulation)")
    if a.dev:
        scorer = a.dev_dir / ".." / ".." / "tools" / "score_diagnosis.py"
        if a.dev_dir.is_dir() and scorer.is_file():
            print(f"\ndevelopment set {a.dev_dir.resolve()}:", flush=True)
            subprocess.run([sys.executable, str(scorer), str(a.dev_dir), "--cmd", CLI,
                            "--reports", str(out / "dev_reports"), "--timeout", str(a.timeout)], cwd=ROOT, check=False)
        else:
            print(f"\n--dev: {a.dev_dir} or {scorer} not found; development set not scored")
    return 0


if __name__ == "__main__":
    sys.exit(main())
