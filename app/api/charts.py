"""Plotly figures of job results, as JSON with plain lists (no binary-encoded arrays)."""

from __future__ import annotations

import base64
import importlib
import json
import logging

import numpy as np

#: job kind -> ("module:function" building the figures, "module:Class" of the result model,
#: whether the builder returns a dict name -> figure rather than one figure)
CHART_BUILDERS: dict[str, tuple[str, str, bool]] = {
    "lobes": ("app.charts.lobes:lobe_figure", "solver.spec:LobeResult", False),
    "atlas": ("app.charts.atlas:atlas_figure", "solver.atlas.spec:AtlasResult", False),
    "simulate": ("app.charts.simulate:simulation_figures", "solver.spec:SimulationResult", True),
    "identify": ("app.api.charts:identification_figures",
                 "solver.identify.report:IdentificationReport", True),
    "diagnose": ("app.api.charts:diagnosis_figures",
                 "solver.diagnose.report:DiagnosisReport", True),
}

_DTYPES = {"f8": np.float64, "f4": np.float32, "i4": np.int32, "u4": np.uint32, "i2": np.int16,
           "u2": np.uint16, "i1": np.int8, "u1": np.uint8, "i8": np.int64, "u8": np.uint64}


def _load(ref: str):
    module, attr = ref.split(":")
    return getattr(importlib.import_module(module), attr)


def plain(obj):
    """``obj`` with every numpy array and plotly typed array (``{"dtype", "bdata"}``) as a list."""
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, dict):
        if "bdata" in obj and "dtype" in obj:
            arr = np.frombuffer(base64.b64decode(obj["bdata"]), dtype=_DTYPES[obj["dtype"]])
            if "shape" in obj:
                shape = obj["shape"]
                shape = [int(s) for s in (shape.split(",") if isinstance(shape, str) else shape)]
                arr = arr.reshape(shape)
            return plain(arr)
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def figures(kind: str, result_text: str, context=None) -> dict | None:
    """The figures of a result by name (Plotly figure objects), or None when the kind has no
    chart builder. ``context`` is what a builder needs besides the result (identifications:
    the loaded campaign)."""
    refs = CHART_BUILDERS.get(kind)
    if refs is None:
        return None
    try:
        build = _load(refs[0])
        model = _load(refs[1])
    except (ImportError, AttributeError):
        # an installation without the chart builders' packages: no chart (404), the reason in the log
        from worker.logs import get_logger, log_event

        log_event(get_logger("api"), "chart.unavailable", logging.WARNING, exc_info=True, kind=kind)
        return None
    result = model.model_validate_json(result_text)
    out = build(result) if context is None else build(result, context)
    return out if refs[2] else {kind: out}


def identification_figures(report, data) -> dict:
    """The figures of an identification: the stability chart(s) with the recorded cuts overlaid
    (first; one per operating condition when the report predicts a boundary: ``stability``,
    ``stability_2``, ...), the measured and fitted FRFs, the mean-force regression (each when the
    report has that section)."""
    from ..charts import identify as charts

    predicted = getattr(charts, "predicted_stability_charts", None)
    stability = (predicted(report, data) if predicted is not None else []) or [charts.stability_chart(data, report)]
    out = {("stability" if i == 0 else f"stability_{i + 1}"): f for i, f in enumerate(stability)}
    coefficient_figure, frf_figure = charts.coefficient_figure, charts.frf_figure
    if report.machine is not None:
        out["frf"] = frf_figure(report, data)
    if report.cutting is not None:
        out["coefficients"] = coefficient_figure(report)
    return out


def diagnosis_figures(report) -> dict:
    """The figures of a diagnosis: the corrected lobes against the nominal boundary with the cuts,
    one per operating condition the report gives a boundary for, coolest first (``stability``,
    ``stability_2``, ...), then the hypotheses' change of BIC (``hypotheses``, when any was fitted)."""
    from ..charts import diagnose as charts

    out = {("stability" if i == 0 else f"stability_{i + 1}"): charts.boundary_figure(report, b)
           for i, b in enumerate(charts.ordered_boundaries(report))}
    if report.hypotheses:
        out["hypotheses"] = charts.hypotheses_figure(report)
    return out


def figure_data(fig) -> dict:
    """A Plotly figure as plain JSON data: plotly>=6 writes numpy arrays as base64 typed arrays
    (``bdata``); clients and tests read plain lists."""
    # to_json then back: plotly's own encoder handles dates, colours and numpy scalars
    return plain(json.loads(fig.to_json()))
