"""One line per result, printed on stderr when ``--out`` sends the JSON to a file: what a user
reads first (the minimum depth limit and its speed; stable or chatter and its frequency; the
identified model; the selected effects; the best speed of each pass of an atlas)."""

from __future__ import annotations


def _num(v: float, digits: int = 3) -> str:
    return f"{v:.{digits}g}"


def lobes_summary(result: dict) -> str:
    points = result["boundary"]
    limited = [p for p in points if p["axial_depth_limit_mm"] is not None]
    head = f"lobes ({result['method']}, {len(points)} speeds): "
    if not limited:
        return head + "stable up to the maximum depth at every speed"
    low = min(limited, key=lambda p: p["axial_depth_limit_mm"])
    text = (f"minimum depth limit {_num(low['axial_depth_limit_mm'])} mm at "
            f"{low['spindle_speed_rpm']:.0f} rpm")
    if low.get("chatter_frequency_hz") is not None:
        text += f" (chatter {low['chatter_frequency_hz']:.0f} Hz)"
    free = len(points) - len(limited)
    if free:
        text += f"; stable up to the maximum depth at {free} speeds"
    return head + text


def simulation_summary(result: dict) -> str:
    where = ""
    if result.get("spindle_speed_rpm") is not None and result.get("axial_depth_mm") is not None:
        where = f" at {result['spindle_speed_rpm']:.0f} rpm, {_num(result['axial_depth_mm'])} mm deep"
    ratio = result["indicators"]["sims_ratio"]
    along = ""
    segs = result.get("path_segments") or []
    if segs:
        first = next((s for s in segs if s["chatter"]), None)
        along = (f"; along the pass stable over all {len(segs)} updates" if first is None else
                 f"; along the pass chatter from x = {first['position_mm'][0]:.1f} mm "
                 f"({sum(s['chatter'] for s in segs)} of {len(segs)} updates)")
    if result["stable"]:
        return f"simulate{where}: stable (force ratio {ratio:.2f}){along}"
    freq = result.get("chatter_frequency_hz")
    at = f" at {freq:.0f} Hz" if freq is not None else ""
    return f"simulate{where}: chatter{at} (force ratio {ratio:.2f}){along}"


def identification_summary(report: dict) -> str:
    parts = []
    machine = report.get("machine")
    if machine:
        freqs = ", ".join(f"{m['frequency_hz']:.0f}" for m in machine["modes"])
        parts.append(f"{len(machine['modes'])} modes ({freqs} Hz)")
    joints = report.get("joints")
    if joints:
        n, held = len(joints["parameters"]), len(joints.get("held_at_nominal") or [])
        count = f"{n} of {n + held} joint parameters" if held else f"{n} joint parameters"
        stopped = ", not converged" if joints.get("converged") is False else ""
        parts.append(f"{count} (cost {joints['initial_cost']:.3g} -> {joints['final_cost']:.3g} at "
                     f"{len(joints['positions'])} axis positions{stopped})")
    cutting = report.get("cutting")
    if cutting:
        parts.append(f"Kt {cutting['kt_n_per_mm2']:.0f}, Kr {cutting['kr_n_per_mm2']:.0f} N/mm^2")
    agreement = report.get("agreement")
    if agreement and agreement.get("labelled"):
        parts.append(f"labels agree on {agreement['agree']} of {agreement['labelled']} cuts")
    predicted = report.get("predicted_stability")
    if predicted and (predicted.get("agreement") or {}).get("labelled"):
        a = predicted["agreement"]
        parts.append(f"the {predicted['model']} model ({predicted['method']}) predicts {a['agree']} of "
                     f"{a['labelled']} labelled cuts")
    if not parts:
        return "identify: nothing identified (see the report's notes)"
    return "identify: " + "; ".join(parts)


def diagnosis_summary(report: dict) -> str:
    if not report["mismatch_found"]:
        return "diagnose: the nominal model explains the cuts (no mismatch found)"
    selected = ", ".join(report["selected"]) or "none"
    return f"diagnose: mismatch at {len(report['where'])} places; selected effects: {selected}"


def atlas_summary(result: dict) -> str:
    stations, passes = result["stations"], result["passes"]
    each = "; ".join(f"pass {p['pass']} best at {p['best_speed_rpm']:.0f} rpm (margin {p['margin']:.2f})"
                     for p in passes)
    unstable = [p["pass"] for p in passes if p["margin"] < 1]
    verdict = (f"no speed keeps pass{'es' if len(unstable) > 1 else ''} {', '.join(map(str, unstable))} stable"
               if unstable else "every pass has a stable speed")
    return (f"atlas ({len(stations)} stations, {len(result['spindle_speed_rpm'])} speeds): {each}; {verdict}")


SUMMARIES = {
    "lobes": lobes_summary,
    "simulate": simulation_summary,
    "identify": identification_summary,
    "diagnose": diagnosis_summary,
    "atlas": atlas_summary,
}
