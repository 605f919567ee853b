"""The atlas along the wall of docs/spec/atlas.md (few stations and speeds): each station's lobes
are the lobes of its reported modes, the pass summaries follow from them, the part thins along
the path, and bad input names its field."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError

from solver import spec
from solver.api import solve_lobes
from solver.atlas.core import interpolate_positions, machine_modes, solve_atlas, stations
from solver.atlas.spec import AtlasRequest
from solver.dynamics.multibody import TOOL_TIP, seed_machine

from _atlas_kit import atlas_request


@pytest.fixture(scope="module")
def atlas():
    req = AtlasRequest.model_validate(atlas_request())
    return req, json.loads(solve_atlas(req).model_dump_json())


def test_result_has_the_wire_format(atlas):
    _, res = atlas
    assert res["format"] == "millstab.atlas-result/1"
    assert [(s["pass"], s["index"]) for s in res["stations"]] == [(p, i) for p in (0, 1) for i in (0, 1, 2)]
    assert [p["pass"] for p in res["passes"]] == [0, 1]


def test_each_station_has_the_lobes_of_its_reported_modes(atlas):
    # the lobe request a user would write from the station's reported modes (millstab lobes)
    req, res = atlas
    for s, p in zip(res["stations"], [0, 0, 0, 1, 1, 1]):
        lobe_req = {
            "system": {"tool": req.system.tool.model_dump(), "cutting": req.system.cutting.model_dump(),
                       "machine": {"modes": s["machine_modes"] + s["workpiece_modes"]}},
            "operation": {"radial_depth_mm": req.toolpath.passes[p].radial_depth_mm,
                          "feed_per_tooth_mm": 0.05, "milling": "down"},
            "spindle_speed_rpm": {"start": 8000, "stop": 20000, "count": 10},
            "max_axial_depth_mm": 60, "method": "sdm", "discretization": 20,
        }
        want = json.loads(solve_lobes(spec.LobeRequest.model_validate(lobe_req)).model_dump_json())
        assert s["lobes"]["boundary"] == want["boundary"]
        limit = [np.inf if b["axial_depth_limit_mm"] is None else b["axial_depth_limit_mm"] for b in want["boundary"]]
        assert s["stable_at_planned_depth"] == [40.0 < v for v in limit]


def test_pass_summary_is_the_speed_with_the_largest_smallest_margin(atlas):
    _, res = atlas
    speeds = np.linspace(8000, 20000, 10)
    for p in (0, 1):
        lim = np.array([[60.0 if b["axial_depth_limit_mm"] is None else b["axial_depth_limit_mm"]
                         for b in s["lobes"]["boundary"]] for s in res["stations"] if s["pass"] == p])
        worst = lim.min(axis=0) / 40.0
        assert res["passes"][p]["best_speed_rpm"] == pytest.approx(speeds[np.argmax(worst)])
        assert res["passes"][p]["margin"] == pytest.approx(worst.max())


def test_the_wall_thins_and_softens_along_the_path(atlas):
    _, res = atlas
    st = res["stations"]
    assert [s["wall_thickness_mm"] for s in st] == pytest.approx([3.0, 2.25, 2.25, 2.25, 1.5, 1.5])
    # removed: 0.75 mm x 40 mm over the length travelled (60 mm per station step)
    assert [s["removed_volume_mm3"] for s in st] == pytest.approx([0, 1800, 3600, 3600, 5400, 7200], rel=1e-9)
    first = [s["workpiece_modes"][0]["frequency_hz"] for s in st]
    # falls at every station of a pass; the end of pass 0 and the start of pass 1 are one state
    assert first[0] > first[1] > first[2] and first[3] > first[4] > first[5]
    assert first[2] == first[3]
    assert first[0] / first[-1] == pytest.approx(2.0, rel=0.1)  # f ~ t: 3 mm -> 1.5 mm
    # the wall modes move the tool's contact across the wall (tool y); the pass back turns the
    # feed around but not the axis of the mode
    assert all(abs(s["workpiece_modes"][0]["direction"][1]) > 0.99 for s in st)


def test_the_contact_follows_the_tool():
    # the uncut wall seen from its centre and from its end: the second mode (a twist of the
    # plate about its vertical centre line) has a node line at x = 0, so it barely moves the
    # contact at the centre and strongly at the end
    from solver.dynamics import fe_workpiece as fe

    wall = fe.Wall(0.120, 0.040, 0.003)
    mat = fe.Material(71.7e9, 0.33, 2810.0, 90.0, 1.5e-6)

    def compliance(x):
        c = fe.Contact(normal_axis=1, normal_sign=1, center=(x, 0.0, 0.0), radius=0.006, z_range=(-0.04, 0.0))
        s = fe.in_process_modes(wall, mat, (), c, modes_kept=2)
        return dict(zip(np.round(s.freq), 1 / s.modes.stiffness)), s.contact_point

    centre, p_centre = compliance(0.0)
    end, p_end = compliance(-0.06)
    assert p_centre[0] == pytest.approx(0.0, abs=1e-9) and p_end[0] == pytest.approx(-0.055)
    f2 = max(end)
    assert centre.get(f2, 0.0) < 1e-2 * end[f2]
    # the stations carry the removal up to the tool
    req = AtlasRequest.model_validate(atlas_request(stations_per_pass=3))
    st = stations(req)
    assert [s.position_mm[0] for s in st] == [-60, 0, 60, 60, 0, -60]
    assert st[1].removed[0].upper[0] == pytest.approx(0.0) and st[2].removed[0].upper[0] == pytest.approx(0.06)


def _err(data) -> str:
    with pytest.raises(ValidationError) as e:
        AtlasRequest.model_validate(data)
    return str(e.value)


def test_bad_paths_name_the_field():
    bad = atlas_request()
    bad["toolpath"]["passes"][0]["from_mm"] = [-70, 0]
    assert "toolpath.passes[0].from_mm" in _err(bad)
    bad = atlas_request()
    bad["toolpath"]["passes"][1]["radial_depth_mm"] = 2.25  # 3 - 0.75 leaves 2.25: nothing would remain
    assert "toolpath.passes[1].radial_depth_mm" in _err(bad)
    bad = atlas_request()
    bad["toolpath"]["passes"] = []
    assert "toolpath.passes" in _err(bad)
    bad = atlas_request()
    bad["toolpath"]["passes"][0]["axial_depth_mm"] = 45  # the wall is 40 mm high
    assert "toolpath.passes[0].axial_depth_mm" in _err(bad)
    bad = atlas_request()
    mode = {"frequency_hz": 2834.0, "damping_ratio": 0.03, "stiffness_n_per_m": 1e7, "direction": "x"}
    bad["system"]["machine"] = {"positions": [{"axes_mm": {"x": -60}, "modes": [mode]},
                                              {"axes_mm": {"x": 30}, "modes": [mode]}]}
    assert "system.machine.positions" in _err(bad)


def test_machine_modes_are_interpolated_between_positions():
    a = {"frequency_hz": 2000.0, "damping_ratio": 0.02, "stiffness_n_per_m": 1e7, "direction": "x"}
    b = {"frequency_hz": 3000.0, "damping_ratio": 0.04, "stiffness_n_per_m": 4e7, "direction": "x"}
    data = atlas_request()
    data["system"]["machine"] = {"positions": [{"axes_mm": {"x": -60}, "modes": [a]}, {"axes_mm": {"x": 60}, "modes": [b]}]}
    req = AtlasRequest.model_validate(data)
    mid = interpolate_positions(req.system.machine, 0.0)
    assert mid.omega_n[0] / (2 * np.pi) == pytest.approx(2500.0)
    assert mid.zeta[0] == pytest.approx(0.03)
    assert 1 / mid.stiffness[0] == pytest.approx(0.5 / 1e7 + 0.5 / 4e7)
    ends = [machine_modes(req, s) for s in stations(req)[:3:2]]
    assert ends[0].stiffness[0] == pytest.approx(1e7) and ends[1].stiffness[0] == pytest.approx(4e7)


def _wire_multibody(model) -> dict:
    return {
        "bodies": [{"name": b.name, "mass_kg": b.mass, "inertia_kg_m2": list(b.inertia),
                    "center_mm": [v * 1e3 for v in b.center], "moves_with": list(b.moves_with)} for b in model.bodies],
        "joints": [{"name": j.name, "parent": j.parent, "child": j.child, "point_mm": [v * 1e3 for v in j.point],
                    "stiffness_n_per_m": list(j.stiffness[:3]), "rotational_stiffness_nm_per_rad": list(j.stiffness[3:]),
                    "damping_ns_per_m": list(j.damping[:3]), "rotational_damping_nms_per_rad": list(j.damping[3:]),
                    "moves_with": list(j.moves_with)} for j in model.joints],
        "tool_body": TOOL_TIP[0], "tool_point_mm": [v * 1e3 for v in TOOL_TIP[1]],
    }


def test_a_multibody_machine_is_evaluated_at_each_stations_axes():
    model = seed_machine()
    data = atlas_request()
    data["system"]["machine"] = {"multibody": _wire_multibody(model)}
    data["toolpath"]["origin_mm"] = [100.0, 50.0, 0.0]
    req = AtlasRequest.model_validate(data)
    for s in stations(req)[:3]:
        got = machine_modes(req, s)
        axes = {"x": (s.position_mm[0] + 100.0) * 1e-3, "y": 50.0e-3, "z": s.position_mm[2] * 1e-3}
        want = model.modes(TOOL_TIP[0], TOOL_TIP[1], axes, f_max=10000.0)
        np.testing.assert_allclose(got.omega_n, want.omega_n, rtol=1e-12)
        np.testing.assert_allclose(got.stiffness, want.stiffness, rtol=1e-9)
    bad = _wire_multibody(model)
    bad["tool_body"] = "nope"
    data["system"]["machine"] = {"multibody": bad}
    assert "tool_body" in _err(data)


def test_an_atlas_with_a_multibody_machine_runs_end_to_end():
    # auto picks krylov for the 25 machine modes + 3 wall modes; the station's lobes are those
    # of its reported modes
    data = atlas_request(count=3)
    data["system"]["machine"] = {"multibody": _wire_multibody(seed_machine())}
    data["method"] = "auto"
    data["stations"] = [5]
    req = AtlasRequest.model_validate(data)
    res = json.loads(solve_atlas(req).model_dump_json())
    (s,) = res["stations"]
    assert s["lobes"]["method"] == "krylov" and len(s["machine_modes"]) > 12
    lobe_req = {
        "system": {"tool": req.system.tool.model_dump(), "cutting": req.system.cutting.model_dump(),
                   "machine": {"modes": s["machine_modes"] + s["workpiece_modes"]}},
        "operation": {"radial_depth_mm": 0.75, "feed_per_tooth_mm": 0.05, "milling": "down"},
        "spindle_speed_rpm": {"start": 8000, "stop": 20000, "count": 3},
        "max_axial_depth_mm": 60, "method": "auto", "discretization": 20,
    }
    want = json.loads(solve_lobes(spec.LobeRequest.model_validate(lobe_req)).model_dump_json())
    assert s["lobes"]["boundary"] == want["boundary"]
