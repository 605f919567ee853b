"""The Python client and the CLI's ``--server`` against a real ``millstab serve`` process: submit,
follow the events, read result and chart; errors as exceptions carrying the problem; the CI gate
``millstab check``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from _cluster_kit import Cluster
from _service_kit import benchmark_lobe_request
from app.cli.main import cli
from app.client import Client, JobFailed, ServiceError
from solver import spec
from solver.api import solve_lobes

pytestmark = pytest.mark.integration

EXAMPLES = Path(__file__).resolve().parents[2] / "app" / "examples"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("client"), None, workers=1, chunk_speeds=20)
    c.serve()
    yield c
    c.stop()


def _run(*args, env: dict | None = None):
    return CliRunner().invoke(cli, [str(a) for a in args], env=env)


def _direct(request: dict) -> dict:
    return json.loads(solve_lobes(spec.LobeRequest.model_validate(request)).model_dump_json())


def test_client_submits_follows_and_reads_result_and_chart(server):
    request = benchmark_lobe_request(count=45)  # 3 chunks of 15 speeds
    seen: list[float] = []
    with Client(server.url) as c:
        job = c.submit("lobes", request)
        assert job["state"] in ("queued", "running", "succeeded") and job["chunks"]["total"] == 3
        done = c.wait(job["id"], progress=seen.append, timeout_s=120)
        assert done["state"] == "succeeded"
        result = c.result(job["id"])
        chart = c.chart(job["id"])
    assert seen and seen[-1] == 1.0 and seen == sorted(seen)  # the events' progress, to the end
    want = _direct(request)["boundary"]
    assert [p["spindle_speed_rpm"] for p in result["boundary"]] == [p["spindle_speed_rpm"] for p in want]
    assert [p["axial_depth_limit_mm"] for p in result["boundary"]] == pytest.approx(
        [p["axial_depth_limit_mm"] for p in want], rel=1e-9)  # chunk speeds within an ulp
    assert chart["data"] and "layout" in chart


def test_client_raises_the_problem_details(server):
    bad = benchmark_lobe_request(count=3)
    bad["operation"]["radial_depth_mm"] = 12.0
    with Client(server.url) as c:
        with pytest.raises(ServiceError) as err:
            c.submit("lobes", bad)
        assert err.value.status == 422
        assert err.value.errors[0]["field"] == "operation.radial_depth_mm"
        assert "operation.radial_depth_mm: got 12.0" in str(err.value)
        with pytest.raises(ServiceError) as err:
            c.result("0" * 32)
        assert err.value.status == 404 and err.value.problem["type"] == "/problems/job-not-found"


def test_a_failed_job_is_raised_with_its_problem(server):
    # the solver refuses what the schema cannot say (multifrequency beyond its harmonics)
    request = benchmark_lobe_request(count=2, method="multifrequency") | {
        "spindle_speed_rpm": {"start": 100.0, "stop": 200.0, "count": 2}}
    with Client(server.url) as c:
        job = c.submit("lobes", request)
        with pytest.raises(JobFailed) as err:
            c.wait(job["id"], timeout_s=120)
    assert err.value.job["state"] == "failed" and err.value.problem["status"] in (422, 500)


def test_unknown_api_key_is_an_error_with_exit_1(server, tmp_path):
    req = tmp_path / "req.json"
    req.write_text(json.dumps(benchmark_lobe_request(count=3)))
    r = _run("lobes", req, "--server", server.url, env={"MILLSTAB_API_KEY": "not-a-key"})
    assert r.exit_code == 1
    assert "401 Unauthorized" in r.stderr and "unknown or revoked API key" in r.stderr


def test_cli_lobes_on_the_server_writes_what_a_local_run_writes(server, tmp_path):
    request = benchmark_lobe_request(count=25)
    req = tmp_path / "req.json"
    req.write_text(json.dumps(request))
    remote, local = tmp_path / "remote.json", tmp_path / "local.json"
    r = _run("lobes", req, "--server", server.url, "--out", remote)
    assert r.exit_code == 0, r.output
    assert r.stderr.strip().splitlines()[-1].startswith("lobes (zoa, 25 speeds): minimum depth limit")
    assert _run("lobes", req, "--out", local).exit_code == 0
    # 25 speeds: two chunks on the server; speeds exact, depths within an ulp of the speeds
    got, want = json.loads(remote.read_text())["boundary"], json.loads(local.read_text())["boundary"]
    assert [p["spindle_speed_rpm"] for p in got] == [p["spindle_speed_rpm"] for p in want]
    assert [p["axial_depth_limit_mm"] for p in got] == pytest.approx([p["axial_depth_limit_mm"] for p in want],
                                                                     rel=1e-9)


def test_cli_simulate_on_the_server(server, tmp_path):
    request = json.loads((EXAMPLES / "simulate_seed_chatter_17800rpm.json").read_text())
    request["revolutions"] = 40
    req = tmp_path / "sim.json"
    req.write_text(json.dumps(request))
    out = tmp_path / "r.json"
    r = _run("simulate", req, "--server", server.url, "--out", out)
    assert r.exit_code == 0, r.output
    result = spec.SimulationResult.model_validate_json(out.read_text())
    assert "simulate at 17800 rpm" in r.stderr
    assert ("chatter" if not result.stable else "stable") in r.stderr.splitlines()[-1]


def test_cli_identify_on_the_server_uploads_the_campaign(server, tmp_path):
    from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
    from solver.io import write_campaign
    from solver.model import ModalSet

    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = (SyntheticCut("a", 16200, 1.0, 0.1), SyntheticCut("b", 17000, 1.0, 0.2))
    truth = SyntheticTruth(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]), cuts=cuts,
                           frf_pairs=(("x", "x"),), revolutions=20)
    camp = write_campaign(make_campaign(truth), tmp_path / "camp.zip")
    out = tmp_path / "report.json"
    r = _run("identify", camp, "--server", server.url, "--out", out)
    assert r.exit_code == 0, r.output
    report = json.loads(out.read_text())
    assert report["format"] == "millstab.identification/1"
    assert report["machine"]["modes"][0]["frequency_hz"] == pytest.approx(2834.0, rel=0.02)
    with Client(server.url) as c:  # the upload is removed again
        assert c.http.get("/v1/campaigns").json()["items"] == []


@pytest.mark.parametrize(("example", "code"), [("simulate_seed_stable_16400rpm.json", 0),
                                               ("simulate_seed_chatter_17800rpm.json", 1)])
def test_check_gates_a_planned_cut_on_the_server(server, tmp_path, example, code):
    out = tmp_path / "verdict.json"
    r = _run("check", EXAMPLES / example, "--server", server.url, "--min-margin", "1.2", "--method", "zoa",
             "--out", out)
    assert r.exit_code == code, r.output
    verdict = json.loads(out.read_text())
    [station] = verdict["stations"]
    assert verdict["passed"] is (code == 0) and station["passed"] is (code == 0)
    # the same gate computed here, without the service
    local = _run("check", EXAMPLES / example, "--min-margin", "1.2", "--method", "zoa")
    assert local.exit_code == code and local.stdout == r.stdout


def test_check_gates_the_stations_of_an_atlas_on_the_server(server, tmp_path):
    from _atlas_kit import atlas_request

    req = tmp_path / "atlas.json"
    req.write_text(json.dumps(atlas_request(stations_per_pass=2, count=1)))
    r = _run("check", req, "--server", server.url, "--min-margin", "1.2", "--spindle-speed-rpm", "12000")
    assert r.exit_code == 1, r.output  # 40 mm deep passes on the thin wall
    assert r.stdout.count("FAIL  pass ") == 4
    local = _run("check", req, "--min-margin", "1.2", "--spindle-speed-rpm", "12000")
    assert local.exit_code == 1 and local.stdout == r.stdout



def test_cli_atlas_on_the_server_writes_what_a_local_run_writes(server, tmp_path):
    from _atlas_kit import atlas_request

    req = tmp_path / "atlas.json"
    req.write_text(json.dumps(atlas_request(stations_per_pass=2, count=2)))
    remote, local = tmp_path / "remote.json", tmp_path / "local.json"
    r = _run("atlas", req, "--server", server.url, "--out", remote)
    assert r.exit_code == 0, r.output
    assert _run("atlas", req, "--out", local).exit_code == 0
    a, b = json.loads(remote.read_text()), json.loads(local.read_text())
    assert a["format"] == "millstab.atlas-result/1" and a["spindle_speed_rpm"] == b["spindle_speed_rpm"]
    assert [p["axial_depth_limit_mm"] for s in a["stations"] for p in s["lobes"]["boundary"]] == pytest.approx(
        [p["axial_depth_limit_mm"] for s in b["stations"] for p in s["lobes"]["boundary"]], rel=1e-9)
    assert r.stderr.strip().splitlines()[-1].startswith("atlas (4 stations, 2 speeds): pass 0 best at ")
