"""The dashboard in headless Chromium (Debian's /usr/bin/chromium through Playwright) against a
real `millstab serve` in the embedded mode."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import httpx
import pytest

from _cluster_kit import Cluster

pytestmark = pytest.mark.browser

CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dash"), None, workers=1)
    c.serve()
    yield c
    c.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    pg = browser.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    # offline: any request that leaves the server fails the test
    pg.route("**/*", lambda route: route.continue_() if route.request.url.startswith(server.url)
             else route.abort())
    pg.goto(server.url + "/")
    pg.wait_for_function("window.millstab && window.millstab.state === 'ready'")
    yield pg
    pg.close()
    assert errors == []


def test_benchmark_lobes_are_plotted_as_the_api_computes_them(page, server):
    assert page.evaluate("typeof Plotly") == "object"  # plotly.js came from the server
    page.select_option('[data-path="method"]', "zoa")
    page.fill('[data-path="spindle_speed_rpm.count"]', "101")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'done' || window.millstab.state === 'error'", timeout=60000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#status")
    job_id = page.evaluate("window.millstab.jobId")
    traces = page.evaluate("document.getElementById('chart').data.map(t => ({name: t.name, x: Array.from(t.x || []), y: Array.from(t.y || [])}))")
    result = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    xs = [p["spindle_speed_rpm"] for p in result["boundary"]]
    ys = [p["axial_depth_limit_mm"] for p in result["boundary"]]
    assert len(xs) == 101
    match = [t for t in traces if len(t["x"]) == len(xs)
             and all(abs(a - b) < 1e-9 for a, b in zip(t["x"], xs))
             and all((a is None and b is None) or (a is not None and b is not None and abs(a - b) < 1e-9)
                     for a, b in zip(t["y"], ys))]
    assert match, [t["name"] for t in traces]
    assert page.get_attribute("#download", "hidden") is None
    assert float(page.get_attribute("#progress", "value") or page.evaluate("document.getElementById('progress').value")) == 1.0


def test_a_coarse_time_domain_boundary_shows_its_warning(page, server):
    page.select_option('[data-path="method"]', "sdm")
    page.fill('[data-path="spindle_speed_rpm.start"]', "1500")
    page.fill('[data-path="spindle_speed_rpm.stop"]', "2000")
    page.fill('[data-path="spindle_speed_rpm.count"]', "3")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'done' || window.millstab.state === 'error'", timeout=60000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#status")
    job_id = page.evaluate("window.millstab.jobId")
    result = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    assert result["warnings"]
    assert page.is_visible("#result-warnings")
    assert page.inner_text("#result-warnings") == "\n".join(f"warning: {w}" for w in result["warnings"])


def test_invalid_field_shows_its_message_next_to_it(page):
    page.fill('[data-path="system.tool.flutes"]', "0")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'invalid'", timeout=20000)
    field = page.locator('.field:has([data-path="system.tool.flutes"])')
    assert "invalid" in field.get_attribute("class")
    msg = field.locator(".msg").inner_text()
    assert "greater than or equal to 1" in msg
    # the other fields carry no message
    assert page.locator(".field.invalid").count() == 1


SEED = Path(__file__).resolve().parents[1] / "data" / "seed-paper-stability"


def _cut_markers(page, selector: str) -> set:
    """(speed, depth, label) of the cut markers plotted in the charts under ``selector``."""
    pts = page.evaluate(
        """(sel) => Array.from(document.querySelectorAll(sel)).filter(d => d.data).flatMap(d => d.data)
             .filter(t => t.mode === 'markers' && (t.yaxis || 'y') === 'y')
             .map(t => ({name: t.name || '', x: Array.from(t.x || []), y: Array.from(t.y || [])}))""",
        selector)
    out = set()
    for t in pts:
        label = t["name"].removeprefix("cuts: ").split(" ")[0]
        if label in ("stable", "chatter", "unknown"):
            out |= {(x, y, label) for x, y in zip(t["x"], t["y"])}
    return out


def test_seed_campaign_upload_shows_its_labelled_cuts_on_the_stability_chart(page, tmp_path):
    doc = json.loads((SEED / "campaign.json").read_text())
    bad = dict(doc, cuts=[dict(doc["cuts"][0], axial_depth_mm=-1.0)] + doc["cuts"][1:])
    bad_zip, good_zip = tmp_path / "bad.zip", tmp_path / "seed-paper-stability.zip"
    for path, content in ((bad_zip, bad), (good_zip, doc)):
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("seed-paper-stability/campaign.json", json.dumps(content))
    page.click('.tab[data-tab="campaign"]')
    # a campaign with a problem: refused, the problem named by file and JSON path
    page.set_input_files("#campaign-file", str(bad_zip))
    page.click("#campaign-upload")
    page.wait_for_function("window.millstab.state === 'invalid'", timeout=20000)
    assert "campaign.json: cuts[0].axial_depth_mm" in page.inner_text("#campaign-errors")
    assert page.is_disabled("#identify")
    # the seed paper's campaign: summary, identification, charts
    page.set_input_files("#campaign-file", str(good_zip))
    page.click("#campaign-upload")
    page.wait_for_function("window.millstab.state === 'uploaded'", timeout=20000)
    assert f"{len(doc['cuts'])} (" in page.inner_text("#campaign-summary")
    page.click("#identify")
    page.wait_for_function("window.millstab.state === 'done' || window.millstab.state === 'error' "
                           "|| window.millstab.state === 'failed'", timeout=90000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#campaign-status")
    assert page.evaluate("window.millstab.chartNames[0]") == "stability"
    plotted = _cut_markers(page, "#chart, #more-charts .more-chart")
    # every labelled cut of the paper is on the stability chart(s) with its recorded label
    assert plotted == {(c["spindle_speed_rpm"], c["axial_depth_mm"], c["label"]) for c in doc["cuts"]}


def test_simulation_figures_are_shown(page, server):
    page.select_option("#example", label="simulate_seed_stable_16400rpm")
    page.wait_for_function("document.getElementById('kind').value === 'simulate'")
    page.fill('[data-path="revolutions"]', "12")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'done' || window.millstab.state === 'error' "
                           "|| window.millstab.state === 'invalid'", timeout=90000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#status")
    job_id = page.evaluate("window.millstab.jobId")
    result = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    assert result["format"] == "millstab.simulation-result/1"
    names = page.evaluate("window.millstab.chartNames")
    assert names[0] == "force" and {"spectrum", "chip_thickness"} <= set(names)
    # the force chart plots the recorded force as the API returns it
    fx = page.evaluate("Array.from(document.getElementById('chart').data.find(t => t.name === 'Fx').y)")
    n = len(result["signals"]["Fx_N"])
    assert fx == result["signals"]["Fx_N"][::max(1, -(-n // 20000))]
    for name in names[1:]:
        assert page.evaluate(f"document.getElementById('chart-{name}').data.length") > 0, name


def test_seed_campaign_diagnosis_shows_the_selected_effect_and_its_chart(page, server, tmp_path):
    good_zip = tmp_path / "seed-paper-stability.zip"
    with zipfile.ZipFile(good_zip, "w") as zf:
        zf.writestr("seed-paper-stability/campaign.json", (SEED / "campaign.json").read_text())
    page.click('.tab[data-tab="campaign"]')
    assert page.is_disabled("#diagnose")
    page.set_input_files("#campaign-file", str(good_zip))
    page.click("#campaign-upload")
    page.wait_for_function("window.millstab.state === 'uploaded'", timeout=20000)
    page.click("#diagnose")
    page.wait_for_function("window.millstab.state === 'done' || window.millstab.state === 'error' "
                           "|| window.millstab.state === 'failed'", timeout=90000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#campaign-status")
    job_id = page.evaluate("window.millstab.jobId")
    assert httpx.get(f"{server.url}/v1/jobs/{job_id}").json()["kind"] == "diagnose"
    report = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    # the summary names the report's selected effects and its fit before and after
    assert page.inner_text("#diagnosis-selected") == ", ".join(report["selected"])
    fit = page.inner_text("#diagnosis-fit")
    for side in ("before", "after"):
        assert f"{report['fit'][side]['label_accuracy']:.3f}" in fit
    # the chart: the nominal boundary (dashed) and the corrected lobes of the first condition, as
    # the report has them; the hypotheses' bars below
    names = page.evaluate("window.millstab.chartNames")
    assert names[0] == "stability" and names[-1] == "hypotheses"
    traces = page.evaluate("Object.fromEntries(document.getElementById('chart').data"
                           ".map(t => [t.name, Array.from(t.y || [])]))")
    # the conditions coolest first
    first = min(report["boundaries"], key=lambda b: (b["workpiece_temperature_degc"], b["workpiece"],
                                                       b["radial_depth_mm"], b["milling"]))
    assert traces["nominal boundary (before)"] == [p["axial_depth_limit_mm"] for p in first["before"]["boundary"]]
    assert traces[f"boundary ({first['after']['method']})"] == [p["axial_depth_limit_mm"] for p in first["after"]["boundary"]]
    # the chart's title is not cut: its headline and its condition fit the chart's width
    widths = page.evaluate("""() => {
        const svg = document.querySelector('#chart .main-svg').getBoundingClientRect();
        const t = document.querySelector('#chart .gtitle').getBoundingClientRect();
        return [t.left, t.right, svg.left, svg.right];
    }""")
    assert widths[0] >= widths[2] and widths[1] <= widths[3], widths
    bars = page.evaluate("Array.from(document.getElementById('chart-hypotheses').data[0].y)")
    assert bars == [h["delta_bic"] for h in report["hypotheses"]]


def test_results_stay_in_their_tab_and_the_progress_bar_resets(page, server):
    page.select_option('[data-path="method"]', "zoa")
    page.fill('[data-path="spindle_speed_rpm.count"]', "21")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'done'", timeout=60000)
    assert page.is_visible("#chart .main-svg") and page.evaluate("document.getElementById('progress').value") == 1
    # the campaign tab does not show the lobe result; back in its own tab, it is there again
    page.click('.tab[data-tab="campaign"]')
    assert not page.is_visible("#output") and not page.is_visible("#download")
    page.click('.tab[data-tab="input"]')
    assert page.is_visible("#output") and page.is_visible("#chart .main-svg")
    # another request: the bar of the last job is reset
    page.select_option("#example", label="simulate_seed_stable_16400rpm")
    page.wait_for_function("document.getElementById('kind').value === 'simulate'")
    assert page.evaluate("document.getElementById('progress').value") == 0
    assert page.inner_text("#status") == ""


def test_lobe_chart_names_the_grey_lobes_once_and_marks_speeds_without_limit(page):
    page.select_option('[data-path="method"]', "zoa")
    page.fill('[data-path="max_axial_depth_mm"]', "1.5")
    page.fill('[data-path="spindle_speed_rpm.count"]', "101")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'done'", timeout=60000)
    legend = page.evaluate("Array.from(document.querySelectorAll('#chart .legend .traces .legendtext'))"
                           ".map(e => e.textContent)")
    assert legend.count("lobes (one per lobe number)") == 1 and not any(t.startswith("lobe ") for t in legend)
    assert "stable up to the depth searched" in legend
    # the legend is right of the plot area: it does not cover the speed axis' title
    box = page.evaluate("""() => {
        const l = document.querySelector('#chart .legend').getBoundingClientRect();
        const t = document.querySelector('#chart .g-xtitle, #chart .g-x2title').getBoundingClientRect();
        return {legendLeft: l.left, legendTop: l.top, legendBottom: l.bottom, titleRight: t.right, titleTop: t.top};
    }""")
    assert box["legendLeft"] >= box["titleRight"] or box["legendBottom"] <= box["titleTop"], box


EXAMPLES = Path(__file__).resolve().parents[2] / "app" / "examples"


def test_every_example_is_offered(page):
    page.wait_for_function("document.querySelectorAll('#example option').length > 1")  # filled after 'ready'
    offered = page.evaluate("Array.from(document.querySelectorAll('#example option')).filter(o => o.value)"
                            ".map(o => o.textContent)")
    assert offered == sorted(p.stem for p in EXAMPLES.glob("*.json"))


def test_atlas_example_runs_and_its_chart_is_plotted_as_the_api_computes_it(page, server):
    page.select_option("#example", label="atlas_wall")
    page.wait_for_function("document.getElementById('kind').value === 'atlas'")
    # the lobe settings and the stations are editable; the radial depth is each pass's own
    assert page.input_value('[data-path="spindle_speed_rpm.count"]') == "80"
    assert page.input_value('[data-path="toolpath.stations_per_pass"]') == "9"
    assert not page.is_visible('[data-path="operation.radial_depth_mm"]')
    assert not page.is_visible('[data-path="revolutions"]')
    # a smaller atlas of the same wall, so that it runs in a browser test's time
    page.fill('[data-path="toolpath.stations_per_pass"]', "3")
    page.fill('[data-path="spindle_speed_rpm.count"]', "12")
    page.click("#run")
    page.wait_for_function("['done', 'error', 'invalid', 'failed'].includes(window.millstab.state)", timeout=240000)
    assert page.evaluate("window.millstab.state") == "done", page.inner_text("#status") + page.inner_text("#errors")
    job_id = page.evaluate("window.millstab.jobId")
    assert httpx.get(f"{server.url}/v1/jobs/{job_id}").json()["kind"] == "atlas"
    result = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    assert result["format"] == "millstab.atlas-result/1" and len(result["stations"]) == 2 * 3
    assert page.evaluate("window.millstab.chartNames") == ["atlas"]
    # the heat map: the limit of every station at every speed, as the result has it
    heat = page.evaluate("(() => { const t = document.getElementById('chart').data.find(t => t.type === 'heatmap');"
                         " return {x: Array.from(t.x), z: Array.from(t.z, (r) => Array.from(r))}; })()")
    assert heat["x"] == result["spindle_speed_rpm"] and len(heat["x"]) == 12
    want = [[result["max_axial_depth_mm"] if p["axial_depth_limit_mm"] is None else p["axial_depth_limit_mm"]
             for p in s["lobes"]["boundary"]] for s in result["stations"]]
    assert heat["z"] == want
    assert page.is_visible("#chart .main-svg") and page.get_attribute("#download", "hidden") is None
    assert page.evaluate("document.getElementById('progress').value") == 1


def test_invalid_atlas_field_shows_its_message_next_to_it(page):
    page.select_option("#example", label="atlas_wall")
    page.wait_for_function("document.getElementById('kind').value === 'atlas'")
    page.fill('[data-path="toolpath.stations_per_pass"]', "1")
    page.click("#run")
    page.wait_for_function("window.millstab.state === 'invalid'", timeout=20000)
    field = page.locator('.field:has([data-path="toolpath.stations_per_pass"])')
    assert "invalid" in field.get_attribute("class")
    assert "greater than or equal to 2" in field.locator(".msg").inner_text()
    assert page.locator(".field.invalid").count() == 1
