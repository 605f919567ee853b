"""What a caller reads when a request is refused: the real field, no Python type names, no union
branches, line and column of malformed JSON, 415 for a body that is not JSON."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.anyio

PROBLEM = "application/problem+json"


async def test_malformed_json_names_line_and_column(client):
    r = await client.post("/v1/lobes", content=b'{"system": {},\n  "operation": }',
                          headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    body = r.json()
    assert body["type"] == "/problems/invalid-json"
    # '}' is the 16th character of line 2
    assert "line 2, column 16" in body["detail"], body


@pytest.mark.parametrize("path", ["/v1/lobes", "/v1/simulations", "/v1/atlases", "/v1/identifications",
                                  "/v1/diagnoses"])
async def test_a_body_that_is_not_json_is_415(client, path):
    r = await client.post(path, content=b"spindle speed 8000", headers={"content-type": "text/plain"})
    assert r.status_code == 415, r.text
    body = r.json()
    assert "text/plain" in body["detail"] and "spindle speed" not in r.text


async def test_a_json_media_type_with_a_suffix_is_json(client, lobe_request):
    r = await client.post("/v1/lobes", content=__import__("json").dumps(lobe_request(count=3)),
                          headers={"content-type": "application/vnd.millstab+json"})
    assert r.status_code == 202, r.text


async def test_cross_field_check_names_the_field(client, lobe_request):
    body = lobe_request(count=3)
    body["operation"]["radial_depth_mm"] = 12.0  # the tool is 10 mm
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422
    [err] = r.json()["errors"]
    assert err["field"] == "operation.radial_depth_mm"
    assert err["value"] == 12.0 and err["message"].startswith("got 12.0, expected at most the tool diameter")


async def test_nested_cross_field_check_names_the_field_and_its_value(client, lobe_request):
    body = lobe_request(count=3)
    body["system"]["tool"]["pitch_angles_deg"] = [180.0, 90.0, 90.0]
    r = await client.post("/v1/lobes", json=body)
    [err] = r.json()["errors"]
    assert err["field"] == "system.tool.pitch_angles_deg"
    assert err["value"] == [180.0, 90.0, 90.0]


async def test_union_branches_are_one_message(client, lobe_request):
    body = lobe_request(count=3)
    body["system"]["machine"]["modes"][0]["direction"] = "q"
    r = await client.post("/v1/lobes", json=body)
    [err] = r.json()["errors"]
    assert err["field"] == "system.machine.modes.0.direction"
    assert "literal[" not in r.text and "list[float]" not in r.text
    assert "'x', 'y' or 'z'" in err["message"] and "list" in err["message"]


async def test_a_missing_object_shows_no_type_name(client, lobe_request):
    body = lobe_request(count=3)
    del body["system"]["tool"]
    r = await client.post("/v1/lobes", json=body)
    [err] = r.json()["errors"]
    assert err["field"] == "system.tool" and "value" not in err
    assert '"dict"' not in r.text


@pytest.mark.parametrize(("path", "value", "field"), [
    (("harmonics",), False, "harmonics"),
    (("system", "tool", "flutes"), True, "system.tool.flutes"),
    (("system", "machine", "modes", 0, "frequency_hz"), True, "system.machine.modes.0.frequency_hz"),
])
async def test_a_boolean_is_not_a_number(client, lobe_request, path, value, field):
    body = lobe_request(count=3)
    node = body
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422, r.text
    # what the CLI and the worker report too: the field, the value, what was expected
    assert r.json()["errors"] == [{"field": field, "message": "Input should be a number, not a boolean",
                                   "value": value}]


async def test_a_boolean_speed_or_depth_of_a_simulation_is_not_a_number(client, lobe_request):
    body = lobe_request(count=3)
    sim = {"system": body["system"], "operation": body["operation"], "spindle_speed_rpm": True,
           "axial_depth_mm": False}
    r = await client.post("/v1/simulations", json=sim)
    assert r.status_code == 422, r.text
    assert r.json()["errors"] == [
        {"field": "spindle_speed_rpm", "message": "Input should be a number, not a boolean", "value": True},
        {"field": "axial_depth_mm", "message": "Input should be a number, not a boolean", "value": False}]


@pytest.mark.parametrize("value", [0, 1, "true"])
async def test_a_number_or_a_string_is_not_a_boolean(client, lobe_request, value):
    body = lobe_request(count=3)
    sim = {"system": body["system"], "operation": body["operation"], "spindle_speed_rpm": 8000.0,
           "axial_depth_mm": 0.5, "thermal": {"heat_fraction": 0.1, "heat_capacity_j_per_k": 50.0,
                                               "conductance_w_per_k": 0.0, "expansion": value}}
    r = await client.post("/v1/simulations", json=sim)
    assert r.status_code == 422, r.text
    assert r.json()["errors"] == [{"field": "thermal.expansion", "message": "Input should be a valid boolean",
                                   "value": value}]


async def test_an_unknown_tag_is_a_choice_at_its_field(client, lobe_request):
    body = lobe_request(count=3)
    body["system"]["workpiece"] = {"geometry": {"kind": "wall", "length_mm": 120}}
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["errors"] == [{"field": "system.workpiece.geometry.kind",
                                   "message": "Input should be 't_bar', 'block' or 'mesh'", "value": "wall"}]
    assert "_geometry_kind" not in r.text
