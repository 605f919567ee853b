"""Calibration of the concealed-effect development campaigns against their truth files.

For each campaign zip in ``../shared/data/concealed-dev`` (relative to the repository root) with a
``<id>.truth.json`` beside it, :func:`solver.identify.calibrate.calibrate_campaign` runs on the
zip alone; the truth file is read only here, afterwards, to score:

- label accuracy per spindle speed: the recomputed label of each cut against the label the shop
  gave (the truth file's per-cut ``label``, the same as the campaign's recorded one);
- K_t and K_r with their 95 % intervals (the amplifier's offset and drift removed from the
  recordings where the teeth leave a gap, :mod:`solver.identify.baseline`; and, as a baseline,
  with the offsets kept) against the truth model's coefficients (at the
  calibration's reference temperature when the truth has a temperature law), whether the
  interval holds the truth, and its half-width in percent;
- the record means of Fx, Fy against the truth's noise-free mean forces, with the baselines
  removed and with the offsets kept, over the cuts whose baseline was removed;
- the edge-term decision against the truth's edge coefficients, and K_t, K_r with edge terms
  always fitted (the baseline the nested-model test replaces);
- the calibrated modes' frequencies against the truth (largest relative error, and largest error
  over its standard deviation; the truth file rounds frequencies to 0.1 Hz);
- time per campaign, against reading the campaign (the baseline, measured in the same run).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/identify_campaigns.py [folder]
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver.identify.baseline import remove_baselines  # noqa: E402
from solver.identify.calibrate import calibrate_campaign  # noqa: E402
from solver.io import read_campaign  # noqa: E402

DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "concealed-dev"


def _truth_coefficients(truth: dict, t_ref: float | None) -> tuple[float, float, float, float]:
    sys_ = next(iter(truth["truth_model"]["systems"].values()))
    cut = sys_["cutting"]
    kt, kr = cut["kt_n_per_mm2"], cut["kr_n_per_mm2"]
    law = cut.get("temperature_law")
    if law and t_ref is not None:
        f = (law["scale_c_per_degc"] * t_ref) ** (-law["exponent_b"])
        kt, kr = kt * f, kr * f
    return kt, kr, cut["kte_n_per_mm"], cut["kre_n_per_mm"]


def _truth_freqs(truth: dict) -> list[float]:
    sys_ = next(iter(truth["truth_model"]["systems"].values()))
    return [m["frequency_hz"] for m in sys_["machine"]["modes"]]


def _mean_force_errors(raw, corrected, truth: dict):
    """RMS error [N] of the record means of Fx, Fy against the truth file's noise-free mean forces,
    with and without the baselines, over the cuts whose baseline was removed (None: no such cut)."""
    clean = {c["id"]: np.asarray(c["mean_force_N"], dtype=float) for c in truth["cuts"] if "mean_force_N" in c}
    fixed, kept = [], []
    for cid, rec in corrected.recordings.items():
        before = raw.recordings[cid]
        if cid not in clean or rec is before:
            continue
        m = lambda r: np.array([np.mean(r.channels["Fx_N"]), np.mean(r.channels["Fy_N"])])  # noqa: E731
        fixed.append(m(rec) - clean[cid])
        kept.append(m(before) - clean[cid])
    if not fixed:
        return None
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=0))  # noqa: E731
    return rms(fixed), rms(kept), len(fixed)


def run(folder: Path) -> int:
    zips = sorted(folder.glob("campaign_*.zip"))
    if not zips:
        print(f"no campaign zips in {folder}")
        return 1
    total_ok = total_n = 0
    held = 0
    for z in zips:
        truth_path = z.with_suffix(".truth.json")
        if not truth_path.exists():
            continue
        truth = json.loads(truth_path.read_text())
        t0 = time.perf_counter()
        data = read_campaign(z)
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        raw, notes = data, []
        data = remove_baselines(raw, notes)
        cal = calibrate_campaign(data)
        t_cal = time.perf_counter() - t0

        labels = {c["id"]: c["label"] for c in truth["cuts"]}
        rpm = {cut.id: cut.spindle_speed_rpm for cut in data.campaign.cuts}
        ok, n = defaultdict(int), defaultdict(int)
        for cid, cc in cal.cuts.items():
            n[rpm[cid]] += 1
            ok[rpm[cid]] += int(cc.label == labels[cid])
        total_ok += sum(ok.values())
        total_n += sum(n.values())
        print(f"{z.stem} ({truth['effect']}): calibrated in {t_cal:.2f} s (reading {t_read:.2f} s, "
              f"ratio {t_cal / t_read:.1f}); label rule {cal.label_rule}")
        print("  labels per speed: " + ", ".join(f"{s:g} rpm {ok[s]}/{n[s]}" for s in sorted(n))
              + f"; all {sum(ok.values())}/{sum(n.values())}")
        co = cal.coefficients
        if co is None:
            print("  coefficients: none")
        else:
            kt_t, kr_t, kte_t, kre_t = _truth_coefficients(truth, cal.reference_temperature)
            for k, name, true in ((0, "Kt", kt_t), (1, "Kr", kr_t)):
                v = co.values[k] * 1e-6
                lo, hi = co.intervals[k] * 1e-6
                inside = lo <= true <= hi
                held += int(inside)
                print(f"  {name} {v:7.1f} N/mm2  95 % [{lo:7.1f}, {hi:7.1f}] (+-{50 * (hi - lo) / v:4.1f} %)  "
                      f"truth {true:7.1f}  {'holds' if inside else 'MISSES'}  error {100 * (v / true - 1):+5.1f} %")
            kept = calibrate_campaign(raw).coefficients
            if kept is not None:
                for k, name, true in ((0, "Kt", kt_t), (1, "Kr", kr_t)):
                    v = kept.values[k] * 1e-6
                    lo, hi = kept.intervals[k] * 1e-6
                    print(f"    baseline, amplifier offsets kept: {name} {v:7.1f} [{lo:7.1f}, {hi:7.1f}] "
                          f"(+-{50 * (hi - lo) / v:5.1f} %) error {100 * (v / true - 1):+5.1f} %  "
                          f"{'holds' if lo <= true <= hi else 'MISSES'}")
            print(f"  {notes[0] if notes else 'force baselines: no recordings'}")
            err = _mean_force_errors(raw, data, truth)
            if err is not None:
                print(f"    mean forces against the truth's noise-free ones, rms over the {err[2]} corrected cuts: "
                      f"{err[0][0]:.3f} / {err[0][1]:.3f} N (Fx / Fy) with the baselines removed, "
                      f"{err[1][0]:.2f} / {err[1][1]:.2f} N with the offsets kept")
            forced = calibrate_campaign(data, edges=True).coefficients
            for k, name, true in ((0, "Kt", kt_t), (1, "Kr", kr_t)):
                v = forced.values[k] * 1e-6
                lo, hi = forced.intervals[k] * 1e-6
                print(f"    baseline, edge terms always fitted: {name} {v:7.1f} [{lo:7.1f}, {hi:7.1f}] "
                      f"(+-{50 * (hi - lo) / v:5.1f} %) error {100 * (v / true - 1):+5.1f} %")
            et = co.edge_test
            print(f"  edge terms: {'fitted' if co.identified[3] else 'zero'} (p = {et.p_value:.2g}); "
                  f"Kte {co.values[3] * 1e-3:.2f} Kre {co.values[4] * 1e-3:.2f} N/mm, truth {kte_t:g} {kre_t:g}; "
                  f"mean-force noise {co.noise[0]:.2f} / {co.noise[1]:.2f} N")
        if cal.modes is not None:
            tf = np.array(_truth_freqs(truth))
            fc = cal.modes.omega_n / (2 * np.pi)
            nearest = np.array([tf[np.argmin(np.abs(tf - f))] for f in fc])
            err = np.max(np.abs(fc / nearest - 1))
            z = np.abs(fc - nearest) / (cal.mode_std[:, 0] / (2 * np.pi))
            print(f"  modes {', '.join(f'{f:.1f}' for f in fc)} Hz ({'/'.join(cal.mode_source)}); largest "
                  f"frequency error vs truth {100 * err:.3f} %, largest |error| / sd {np.nanmax(z):.1f}")
        print(f"  noise per channel: " + ", ".join(f"{k} {v:.3f} N" for k, v in cal.noise.items()))
    print(f"all campaigns: labels {total_ok}/{total_n} ({100 * total_ok / max(total_n, 1):.1f} %), "
          f"Kt/Kr intervals holding the truth {held}/{2 * len(zips)}")
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT.resolve()))
