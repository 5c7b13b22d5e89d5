"""Browser test: the real server on a free port, headless Debian chromium driven by Playwright.

Loads the console, starts a sim run, waits for the map to appear, draws a landing circle and
waits for a site to be listed. Screenshots are kept in tests/e2e/artifacts/.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from server.process import ServerProcess

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).parent / "artifacts"


MISSION = """\
# A small rock field for the browser test.
name: e2e
terrain:
  size: [24.0, 24.0]
  resolution: 0.04
  plane: {slope_deg: 3.0}
  rocks: {density: 0.05, diameter: 0.4}
  seed: 3
flight:
  waypoints: [[4.0, 12.0, 5.5], [20.0, 12.0, 5.5]]
  speed: 2.0
  frame_rate: 2.0
camera: {width: 320, height: 240, hfov_deg: 100}
map: {layers: 3, resolution: 0.08, size: 256}
detector: {roughness_max: 0.08}
pipeline: {detect_period: 1.0}
"""


LAND_TARGET = (Path(__file__).resolve().parents[2] / "missions" / "land_target.yaml").read_text()


@pytest.fixture()
def server(tmp_path):
    missions = {"e2e": MISSION, "land_target": LAND_TARGET}
    with ServerProcess(missions, "e2e-token", root=tmp_path) as srv:
        yield srv.url


@pytest.fixture()
def page():
    """A headless Debian chromium page (1400 x 900); fails the test on any script error."""
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        try:
            p = browser.new_page(viewport={"width": 1400, "height": 900})
            p.on("pageerror", lambda e: errors.append(str(e)))
            yield p
        finally:
            browser.close()
    assert not errors, errors


def test_console_run_circle_site(server, page):
    page.goto(f"{server}/#token=e2e-token")
    page.get_by_test_id("mission-item").filter(has_text="e2e").first.click()
    page.get_by_test_id("start-run").click()
    page.wait_for_function("() => window.consoleState && window.consoleState.mapCells > 500",
                           timeout=60_000)
    page.screenshot(path=str(ARTIFACTS / "console_map.png"))
    box = page.get_by_test_id("map-canvas").bounding_box()
    # a circle around the middle of the flight line: world (12, 12), radius 3 m
    cx, cy = page.evaluate("() => window.consoleState.worldToScreen(12, 12)")
    edge_x, _ = page.evaluate("() => window.consoleState.worldToScreen(15, 12)")
    page.keyboard.down("Shift")
    page.mouse.move(box["x"] + cx, box["y"] + cy)
    page.mouse.down()
    page.mouse.move(box["x"] + edge_x, box["y"] + cy, steps=8)
    page.mouse.up()
    page.keyboard.up("Shift")
    page.get_by_test_id("circle-item").first.wait_for(timeout=20_000)
    page.get_by_test_id("site-row").first.wait_for(timeout=60_000)
    status = page.get_by_test_id("circle-status").first.inner_text()
    page.screenshot(path=str(ARTIFACTS / "console_circle.png"))
    assert "ok" in status.lower()


def test_console_follows_a_closed_loop_landing(server, page):
    """A land_target run: the behaviour panel appears and follows it to touchdown."""
    page.goto(f"{server}/#token=e2e-token")
    page.get_by_test_id("mission-item").filter(has_text="land_target").first.click()
    page.locator("select").filter(has_text="×1").first.select_option(label="×8")
    page.get_by_test_id("start-run").click()
    page.get_by_test_id("behaviour-panel").wait_for(state="visible", timeout=30_000)
    page.wait_for_function(
        "() => document.querySelector('[data-testid=behaviour-state]')"
        "?.textContent.includes('landed')", timeout=90_000)
    page.screenshot(path=str(ARTIFACTS / "console_behaviour.png"))
    events = page.get_by_test_id("behaviour-event").all_inner_texts()
    assert any("survey" in e for e in events) and any("touch" in e for e in events)
