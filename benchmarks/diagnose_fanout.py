"""One diagnosis job in the embedded mode on 1, then 2, local workers: how much the spreading of
its cut simulations over the idle workers (``MILLSTAB_DIAGNOSIS_FANOUT``) saves.

The campaign is simulated here once from the seed paper's model (``--speeds`` x ``--depths``
recorded cuts of ``--revolutions`` revolutions each), zipped, uploaded to a fresh
``millstab serve`` (data folder of its own, ``MILLSTAB_WORKERS`` 1 or 2) and diagnosed as a
job. The wall time is the job's own (``provenance.elapsed_s``: from its start on a worker to its
result), so the upload and the polling do not count. The two configurations are measured in
alternating rounds (1, 2, 1, 2 workers with ``--rounds 2``), each on a fresh server, so that a
drift of the machine's load biases neither; each configuration's figure is the median of its
rounds. Both reports must agree (the fan-out changes where the cuts are simulated, not what).

For scale, the same diagnosis is also run in this process as ``millstab diagnose`` runs it
(no service: serially, then in a pool of 2 processes): the pool's speed-up is what the machine
gives two processes simulating cuts at once, the ceiling of the service's. On 2 cores shared
with the API process, and with the diagnosis's searches asking for rounds of 2 to 20 cuts,
well under 2x is that ceiling.

    python benchmarks/diagnose_fanout.py [--rounds 2] [--speeds 5] [--depths 4] [--revolutions 60]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from service import free_port, stop, wait_healthy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "tests" / "data" / "seed-paper-stability" / "campaign.json"


def campaign_zip(folder: Path, speeds: int, depths: int, revolutions: int) -> bytes:
    """A recorded campaign of ``speeds`` x ``depths`` cuts of the seed paper's model, as a zip."""
    import numpy as np

    from solver.diagnose.likelihood import ModelState
    from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign
    from solver.io.campaign import write_campaign

    m = json.loads(SEED.read_text())["model"]
    nominal = nominal_model(m["system"], m["operation"])
    cuts = grid_cuts(np.linspace(16200.0, 19400.0, speeds), np.linspace(0.5, 2.0, depths), "block", prefix="b")
    data = simulated_campaign(nominal, ModelState(copy.deepcopy(m["system"])), cuts, {"block": {}},
                              revolutions=revolutions)
    return write_campaign(data, folder / "campaign.zip").read_bytes()


def run(n_workers: int, blob: bytes, tmp: Path, tag: str) -> tuple[float, dict]:
    """Job wall time [s] and report of one diagnosis on a fresh embedded server."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MILLSTAB_")}
    env.update(MILLSTAB_DATA_DIR=str(tmp / f"data-{tag}"), MILLSTAB_WORKERS=str(n_workers),
               OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "app.cli.main", "serve", "--port", str(port)], env=env, cwd=ROOT,
                         stdout=open(tmp / f"serve-{tag}.log", "ab"), stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as c:
            wait_healthy(c, 180, tmp / f"serve-{tag}.log")
            time.sleep(2.0)  # every worker warm and recorded alive (the fan-out counts the idle ones)
            cid = c.post("/v1/campaigns", content=blob, headers={"content-type": "application/zip"}).json()["id"]
            loc = c.post("/v1/diagnoses", json={"campaign_id": cid}).headers["location"]
            while (job := c.get(loc).json())["state"] not in ("succeeded", "failed", "cancelled"):
                time.sleep(0.5)
            if job["state"] != "succeeded":
                raise RuntimeError(f"diagnosis {job['state']}: {job.get('error')}")
            report = c.get(loc + "/result").json()
    finally:
        stop(p)
    return float(report["provenance"]["elapsed_s"]), report


def in_process(blob: bytes, workers: int) -> float:
    """Wall time [s] of the diagnosis run here, as the CLI runs it (a pool of ``workers``)."""
    from solver.api import solve_diagnosis

    t0 = time.perf_counter()
    solve_diagnosis(blob, workers=workers)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2, help="rounds of each configuration, alternating")
    ap.add_argument("--speeds", type=int, default=5)
    ap.add_argument("--depths", type=int, default=4)
    ap.add_argument("--revolutions", type=int, default=60)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="millstab-fanout-") as d:
        tmp = Path(d)
        t0 = time.perf_counter()
        blob = campaign_zip(tmp, args.speeds, args.depths, args.revolutions)
        print(f"campaign: {args.speeds * args.depths} recorded cuts of {args.revolutions} revolutions "
              f"(simulated in {time.perf_counter() - t0:.1f} s)")
        walls: dict[int, list[float]] = {1: [], 2: []}
        reports = []
        for r in range(args.rounds):
            for n in (1, 2):
                wall, report = run(n, blob, tmp, f"{n}w{r}")
                walls[n].append(wall)
                reports.append({k: v for k, v in report.items() if k != "provenance"})
                print(f"round {r + 1}, {n} worker{'s' if n > 1 else ''}: {wall:.1f} s")
        same = all(rep == reports[0] for rep in reports)
        w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
        print(f"diagnosis job wall time (median of {args.rounds}): 1 worker {w1:.1f} s, 2 workers {w2:.1f} s, "
              f"speed-up {w1 / w2:.2f}x; reports identical: {same}")
        p1, p2 = in_process(blob, 1), in_process(blob, 2)
        print(f"in this process (the CLI's path): serial {p1:.1f} s, pool of 2 {p2:.1f} s, speed-up {p1 / p2:.2f}x")
        if not same:
            sys.exit(1)


if __name__ == "__main__":
    main()
