"""The job kinds: one table from a kind name to its request model, solver and chunking.

Names are ``"module:attribute"`` strings, imported on first use, so that the API process can read
this table (to validate and split requests) without importing the numerical kernels. To add a
kind, add one entry to :data:`KINDS`.
"""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class JobKind:
    """How to run one kind of job.

    Parameters
    ----------
    request_model : str
        ``"module:Class"`` of the pydantic request model (from :mod:`solver.spec`).
    solver : str
        ``"module:function"`` called as ``solver(request, progress)``; returns a pydantic model.
    split : callable or None
        ``split(request_json, chunk_size) -> list of request_json``: chunks that run in parallel.
        None: the job is one unit.
    merge : callable or None
        ``merge(list of result_json, chunk_request_json) -> result_json``: the job result from
        its chunk results (``chunk_request_json``: the request of one chunk, for what is the
        same in every chunk).
    public : bool
        Whether clients may submit it (``ping`` is the health check's own kind).
    """

    request_model: str
    solver: str
    split: Callable[[dict, int], list[dict]] | None = None
    merge: Callable[[list[dict]], dict] | None = None
    public: bool = True

    def model(self):
        return _load(self.request_model)

    def solve(self):
        return _load(self.solver)


def _load(ref: str):
    module, attr = ref.split(":")
    return getattr(importlib.import_module(module), attr)


# ------------------------------------------------------------------------------- lobes chunking
def split_lobes(request: dict, chunk_size: int) -> list[dict]:
    """Split a lobe request into requests over consecutive runs of at most ``chunk_size`` of its
    speeds; together they cover exactly the requested speeds, in order."""
    rng = request["spindle_speed_rpm"]
    count = int(rng["count"])
    if count <= chunk_size:
        return [request]
    speeds = np.linspace(float(rng["start"]), float(rng["stop"]), count)
    n_chunks = -(-count // chunk_size)
    # near-equal chunks, so that the last one is not a straggler of a few speeds
    bounds = np.linspace(0, count, n_chunks + 1).round().astype(int)
    out = []
    for i0, i1 in zip(bounds[:-1], bounds[1:]):
        sub = dict(request)
        sub["spindle_speed_rpm"] = {"start": float(speeds[i0]), "stop": float(speeds[i1 - 1]), "count": int(i1 - i0)}
        out.append(sub)
    return out


def _resolution_warnings(boundary: list[dict], request: dict) -> list[str]:
    """The time-domain resolution warning of :mod:`solver.stability` for these boundary points."""
    from types import SimpleNamespace

    from solver.spec import LobeRequest
    from solver.stability import resolution_warnings

    req = LobeRequest.model_validate(request)
    # the warning reads only the speeds [rad/s] and the chatter frequencies [Hz] of the boundary
    lobes = SimpleNamespace(
        omega_spindle=np.array([p["spindle_speed_rpm"] for p in boundary], dtype=float) * 2 * np.pi / 60,
        chatter_freq=np.array([np.nan if p["chatter_frequency_hz"] is None else p["chatter_frequency_hz"]
                               for p in boundary], dtype=float),
    )
    return list(resolution_warnings(lobes, req.system.tool.flutes, req.discretization))


def merge_lobes(results: list[dict], chunk_request: dict | None = None) -> dict:
    """Merge the lobe results of consecutive speed chunks into one result.

    The boundary points are concatenated in speed order; the per-lobe curves (zoa) are joined by
    lobe number; spectral maps are joined along the speed axis when their depth grids agree;
    ``elapsed_s`` is the sum of the chunks' computing times; the boundary's speeds are those of
    the whole request (as a request in one piece gives them). The time-domain methods' resolution
    warning is counted again over all the speeds (``chunk_request`` gives flutes and
    discretization); other warnings are kept once each.
    """
    if len(results) == 1:
        return results[0]
    first = results[0]
    merged: dict[str, Any] = {k: v for k, v in first.items()}
    boundary = [p for r in results for p in r["boundary"]]
    # the speeds of the whole request: a chunk re-spaces its speeds from its own ends, a few ulp
    # off; the first and the last speed are the request's start and stop exactly
    grid = np.linspace(boundary[0]["spindle_speed_rpm"], boundary[-1]["spindle_speed_rpm"], len(boundary))
    merged["boundary"] = [{**p, "spindle_speed_rpm": float(n)} for p, n in zip(boundary, grid)]
    merged["elapsed_s"] = float(sum(r.get("elapsed_s", 0.0) for r in results))
    warnings: list[str] = []
    time_domain = first.get("method") in ("sdm", "fdm", "krylov") and chunk_request is not None
    for r in results:
        own = set(_resolution_warnings(r["boundary"], chunk_request)) if time_domain else set()
        warnings += [w for w in r.get("warnings", []) if w not in own and w not in warnings]
    if time_domain:
        warnings += _resolution_warnings(merged["boundary"], chunk_request)
    merged["warnings"] = warnings
    if all(r.get("lobes") is not None for r in results):
        by_number: dict[int, dict[tuple, tuple]] = {}
        for r in results:
            for c in r["lobes"]:
                pts = by_number.setdefault(int(c["lobe_number"]), {})
                for n, a, f in zip(c["spindle_speed_rpm"], c["axial_depth_mm"], c["chatter_frequency_hz"]):
                    pts[(n, a, f)] = (n, a, f)
        curves = []
        for number in sorted(by_number):
            pts = sorted(by_number[number].values(), key=lambda t: (t[2], t[0]))
            curves.append({
                "lobe_number": number,
                "spindle_speed_rpm": [p[0] for p in pts],
                "axial_depth_mm": [p[1] for p in pts],
                "chatter_frequency_hz": [p[2] for p in pts],
            })
        merged["lobes"] = curves
    else:
        merged["lobes"] = None
    maps = [r.get("spectral_map") for r in results]
    if all(m is not None for m in maps) and all(m["axial_depth_mm"] == maps[0]["axial_depth_mm"] for m in maps):
        merged["spectral_map"] = {
            "spindle_speed_rpm": [v for m in maps for v in m["spindle_speed_rpm"]],
            "axial_depth_mm": maps[0]["axial_depth_mm"],
            "spectral_radius": [row for m in maps for row in m["spectral_radius"]],
        }
    else:
        merged["spectral_map"] = None
    return merged


# ------------------------------------------------------------------------------ atlas chunking
def split_atlas(request: dict, chunk_size: int) -> list[dict]:
    """Split an atlas request into requests over runs of its stations: each chunk holds at most
    ``chunk_size`` station-speeds (at least one station), so that stations run in parallel."""
    from solver.atlas.spec import AtlasRequest

    req = AtlasRequest.model_validate(request)
    chosen = list(range(req.station_count())) if req.stations is None else sorted(req.stations)
    per_chunk = max(1, chunk_size // max(1, req.spindle_speed_rpm.count))
    if len(chosen) <= per_chunk:
        return [request]
    n_chunks = -(-len(chosen) // per_chunk)
    bounds = np.linspace(0, len(chosen), n_chunks + 1).round().astype(int)
    return [{**request, "stations": chosen[i0:i1]} for i0, i1 in zip(bounds[:-1], bounds[1:])]


def merge_atlas(results: list[dict], chunk_request: dict | None = None) -> dict:
    """Merge the atlas results of station chunks: stations in path order, the pass summaries
    recomputed over all of them, ``elapsed_s`` the sum of the chunks' computing times."""
    from solver.atlas.spec import AtlasResult, pass_summaries

    if len(results) == 1:
        return results[0]
    parts = [AtlasResult.model_validate(r) for r in results]
    stations = sorted((s for p in parts for s in p.stations), key=lambda s: (s.pass_, s.index))
    first = parts[0]
    merged = AtlasResult(
        stations=stations,
        passes=pass_summaries(stations, np.asarray(first.spindle_speed_rpm), first.max_axial_depth_mm),
        spindle_speed_rpm=first.spindle_speed_rpm, max_axial_depth_mm=first.max_axial_depth_mm,
        elapsed_s=float(sum(p.elapsed_s for p in parts)),
    )
    return json.loads(merged.model_dump_json())


# ---------------------------------------------------------------------------- identification
class IdentifyPayload:
    """The unit of an identification or a diagnosis job: the stored campaign's id and its zip
    (base64), so that a worker on another machine needs no shared folder. Jobs carry the zip's
    SHA-256 (``campaign_sha256``) instead: :func:`worker.execute.run_unit` reads the zip, stored
    once in the job store, and puts it here before validation."""

    @staticmethod
    def model_validate(data: dict) -> dict:
        if not isinstance(data, dict) or not isinstance(data.get("zip_base64"), str):
            from solver.errors import InvalidInputError

            raise InvalidInputError("zip_base64", type(data).__name__, "the campaign zip as base64 text")
        return data


def identify(payload: dict, progress=None):
    """Run :func:`solver.api.solve_identification` on the payload's campaign."""
    import base64

    from solver.api import solve_identification

    return solve_identification(base64.b64decode(payload["zip_base64"]), progress)


def diagnose(payload: dict, progress=None):
    """Run :func:`solver.api.solve_diagnosis` on the payload's campaign."""
    import base64

    from solver.api import solve_diagnosis

    from .config import Settings
    from .fanout import diagnosis_mapper

    settings = Settings()
    # inside a job unit, the cut simulations spread over the idle workers (worker.fanout)
    mapper, progress = diagnosis_mapper(progress, settings)
    return solve_diagnosis(base64.b64decode(payload["zip_base64"]), progress,
                           workers=settings.diagnosis_threads, mapper=mapper)


# ------------------------------------------------------------------------------------ health
class PingRequest:
    """The health check's job: proves that a queued job is picked up and run by a worker."""

    @staticmethod
    def model_validate(data: dict) -> dict:
        return data


def ping(request: dict, progress=None) -> dict:
    if progress is not None:
        progress(1.0)
    return {"format": "millstab.ping/1", "pong": True}


#: kind name -> how to run it
KINDS: dict[str, JobKind] = {
    "lobes": JobKind(
        request_model="solver.spec:LobeRequest",
        solver="solver.api:solve_lobes",
        split=split_lobes,
        merge=merge_lobes,
    ),
    "simulate": JobKind(
        request_model="solver.spec:SimulationRequest",
        solver="solver.api:solve_simulation",
    ),
    "atlas": JobKind(
        request_model="solver.atlas.spec:AtlasRequest",
        solver="solver.atlas.core:solve_atlas",
        split=split_atlas,
        merge=merge_atlas,
    ),
    "identify": JobKind(
        request_model="worker.kinds:IdentifyPayload",
        solver="worker.kinds:identify",
    ),
    "diagnose": JobKind(
        request_model="worker.kinds:IdentifyPayload",
        solver="worker.kinds:diagnose",
    ),
    "ping": JobKind(
        request_model="worker.kinds:PingRequest",
        solver="worker.kinds:ping",
        public=False,
    ),
}


def dumps(obj: Any) -> str:
    """Compact JSON text of a result or request (pydantic models or plain data).

    JSON has no NaN or infinity (pydantic would write ``null`` and the stored result could not be
    read back): a non-finite number raises :class:`ValueError` naming its field, so that the job
    fails with that message instead of storing what cannot be read.
    """
    if hasattr(obj, "model_dump_json"):
        where = _non_finite(obj.model_dump(mode="python"), "")
        if where is not None:
            raise ValueError(f"the result field {where[0]} is {where[1]!r}, not a finite number")
        return obj.model_dump_json()
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


def _non_finite(value: Any, path: str) -> tuple[str, float] | None:
    """(path, value) of the first NaN or infinite float in plain data, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (path or "(root)", value)
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for p, v in items:
        found = _non_finite(v, p)
        if found is not None:
            return found
    return None
