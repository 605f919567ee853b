"""The dashboard in headless Chromium (Debian's /usr/bin/chromium through Playwright) against a
real `millstab serve` in the embedded mode."""

from __future__ import annotations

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
