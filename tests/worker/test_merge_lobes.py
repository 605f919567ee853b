"""A lobe job split in speed chunks reads as one request: its warnings count over every speed."""

from __future__ import annotations

import json

from _service_kit import benchmark_lobe_request
from solver.api import solve_lobes
from solver.spec import LobeRequest
from worker.kinds import merge_lobes, split_lobes


def _solve(request: dict) -> dict:
    return json.loads(solve_lobes(LobeRequest.model_validate(request)).model_dump_json())


def test_resolution_warning_counts_the_whole_request():
    # sdm with 4 steps per tooth pass under-resolves the chatter vibration at the low speeds
    request = benchmark_lobe_request(count=12, method="sdm") | {"discretization": 4}
    whole = _solve(request)
    assert whole["warnings"], "the request must under-resolve somewhere"
    assert "of 12 speeds" in whole["warnings"][0]
    chunks = split_lobes(request, 5)
    assert len(chunks) == 3
    parts = [_solve(c) for c in chunks]
    assert any("of 4 speeds" in w for p in parts for w in p["warnings"])  # each chunk counts its own
    merged = merge_lobes(parts, chunks[-1])
    assert merged["warnings"] == whole["warnings"]


def test_speeds_come_back_as_requested():
    # 5500 rpm goes through rad/s and back as 5499.999999999999: the result names it 5500
    request = benchmark_lobe_request(count=3) | {"spindle_speed_rpm": {"start": 5400.0, "stop": 5600.0, "count": 3}}
    speeds = [p["spindle_speed_rpm"] for p in _solve(request)["boundary"]]
    assert speeds == [5400.0, 5500.0, 5600.0]
