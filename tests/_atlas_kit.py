"""Atlas requests shared by the solver, CLI and API tests: the wall of docs/spec/atlas.md with
few stations and speeds."""

from __future__ import annotations

import copy
import json
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "app" / "examples" / "atlas_wall.json"


def atlas_request(stations_per_pass: int = 3, count: int = 10, modes_kept: int = 3, **overrides) -> dict:
    """The example wall (120 x 40 x 3 mm, two 0.75 mm full-height passes), made small."""
    req = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    req["toolpath"]["stations_per_pass"] = stations_per_pass
    req["spindle_speed_rpm"] = {"start": 8000, "stop": 20000, "count": count}
    req["system"]["workpiece"]["modes_kept"] = modes_kept
    req["method"] = "sdm"
    req["discretization"] = 20
    req.update(copy.deepcopy(overrides))
    return req
