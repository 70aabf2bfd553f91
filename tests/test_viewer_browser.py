"""The viewer in a real browser: headless Debian Chromium driven by Playwright (no downloaded browser).

One page for the whole module (browser start-up and the planner's first compile dominate): it connects,
shows the controls, a slider and the "Plan" button change the path the server holds, a click on the
terrain sets the goal, a click in the sky, a goal in an obstacle and a bad map file show messages in the
page, and a screenshot
of the rendered terrain is saved to test-artifacts/viewer_step.png.
"""

import re
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
# Chromium flags: no sandbox (root in a container), software WebGL, nothing phoning home.
FLAGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 960, "height": 600}  # small: software WebGL renders every frame on the CPU

if not CHROMIUM.exists():
    pytest.skip("browser test needs Debian chromium at /usr/bin/chromium (apt-get install -y chromium)", allow_module_level=True)
from playwright import sync_api  # noqa: E402  (a dev dependency: missing it is a failure, not a skip)


def _wait(pred, timeout=45.0, what="condition"):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _control(page, label):
    """The GUI row a viser label names: the label and its control share one Mantine flex row. (The
    ``<label for=...>`` points at the slider's root div, or at nothing for text inputs, so Playwright's
    get_by_label cannot resolve them.)"""
    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$"))
    assert lab.count() == 1, f"no single GUI label {label!r}"
    return lab.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")


def _path_key(app):
    return {m: s.round(4).tobytes() for m, s in app.path.items()}


def _canvas_stats(png: bytes):
    """Grey-level std and non-background fraction of the 3-D view left of the GUI panel."""
    import io as _io

    from PIL import Image

    img = np.asarray(Image.open(_io.BytesIO(png)).convert("RGB")).astype(float)
    h, w = img.shape[:2]
    view = img[int(0.27 * h) : int(0.9 * h), int(0.05 * w) : int(0.6 * w)]  # below the WebGL notice, left of the GUI panel
    grey = view.mean(-1)
    background = (np.abs(view - 255.0).max(-1) < 8)  # viser's light theme clears to white
    return float(grey.std()), float(1.0 - background.mean())


@pytest.fixture(scope="module")
def session():
    from m4jax.terrain.scenarios import scenario
    from m4jax.viewer import show

    step = scenario("step")
    app = show(step)
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(app.url)
        page.get_by_role("button", name="Plan").wait_for(timeout=30_000)
        try:
            yield app, page, step
        finally:
            browser.close()
            app.stop()


def test_page_connects_and_shows_controls(session):
    app, page, _ = session
    page.get_by_text("Connected").wait_for(timeout=30_000)
    _wait(lambda: len(app.server.get_clients()) == 1, what="the client to register")
    for label in ("fly power (W)", "drive power (W)", "morph cost (J)", "clearance (m)"):
        assert _control(page, label).locator("[role=slider]").count() == 1, label
    assert _control(page, "layer").locator("input").count() >= 1  # Mantine Select: visible + hidden input
    assert _control(page, "map file").locator("input").count() == 1
    for name in ("Plan", "Load map"):
        assert page.get_by_role("button", name=name).is_visible()
    page.get_by_text("planned in").first.wait_for(timeout=30_000)  # the start-up plan's time is shown


def test_screenshot_shows_rendered_terrain(session):
    app, page, _ = session
    ARTIFACTS.mkdir(exist_ok=True)
    stats = (0.0, 0.0)
    t0 = time.time()
    while time.time() - t0 < 45:  # software WebGL: wait until the mesh is drawn
        png = page.screenshot()
        stats = _canvas_stats(png)
        if stats[0] > 15 and stats[1] > 0.2:
            break
        time.sleep(0.5)
    (ARTIFACTS / "viewer_step.png").write_bytes(png)
    std, covered = stats
    assert std > 15 and covered > 0.2, f"3-D view looks blank: grey std {std:.1f}, non-background {covered:.0%}"


def test_slider_in_page_replans(session):
    app, page, _ = session
    before, count = _path_key(app), app.plan_count
    thumb = _control(page, "fly power (W)").locator("[role=slider]")
    thumb.focus()
    page.keyboard.press("Home")  # 1 W: flying becomes nearly free
    _wait(lambda: app.plan_count > count and _path_key(app) != before, what="a replan after the slider moved")
    _wait(lambda: not app._plan_lock.locked(), what="the replan to settle")
    assert app.energy.modes[app.energy.index("fly")].power_W == 1.0
    assert float(app.gui_fly.value) == 1.0
    page.keyboard.press("End")
    _wait(lambda: app.energy.modes[app.energy.index("fly")].power_W == 3000.0 and not app._plan_lock.locked(), what="3000 W (the slider's end)")


def test_plan_button_replans(session):
    app, page, _ = session
    app.set_endpoint("goal", (20.0, 3.0), replan=False)  # move the goal without planning ...
    before, count = _path_key(app), app.plan_count
    page.get_by_role("button", name="Plan").click()  # ... then press Plan in the page
    _wait(lambda: app.plan_count > count and _path_key(app) != before, what="a plan after pressing Plan")
    np.testing.assert_allclose(app.plan.waypoints[-1, :2], (20.0, 3.0), atol=0.1)


def test_click_on_terrain_sets_goal_and_sky_click_shows_message(session):
    app, page, step = session
    goal, count = app.goal, app.plan_count
    page.mouse.click(0.35 * VIEWPORT["width"], 0.55 * VIEWPORT["height"])  # on the mesh, left of centre
    _wait(lambda: app.goal != goal and app.plan_count > count, what="a goal from the click")
    assert bool(step.grid.contains(np.array(app.goal))) and app.goal[0] < step.grid.center[0]
    page.mouse.click(0.5 * VIEWPORT["width"], 0.08 * VIEWPORT["height"])  # the sky above the map
    page.get_by_text("click missed the terrain").first.wait_for(timeout=20_000)
    app.set_endpoint("goal", (7.0, 6.0))  # on the plateau's riser: an obstacle for every ground mode
    page.get_by_text("not allowed for any ground mode").first.wait_for(timeout=20_000)
    app.set_endpoint("goal", step.goal)
    assert app.plan is not None and app.plan.reachable


def test_bad_map_file_shows_message_and_server_lives(session, tmp_path):
    app, page, _ = session
    bad = tmp_path / "cube.npz"
    np.savez(bad, height=np.zeros((4, 5, 6)), resolution=0.1)
    box = _control(page, "map file").locator("input")
    box.fill(str(bad))
    box.press("Enter")
    _wait(lambda: app.gui_map_path.value == str(bad), what="the typed path to reach the server")
    page.get_by_role("button", name="Load map").click()
    page.get_by_text("3 dimension(s)").first.wait_for(timeout=20_000)
    count = app.plan_count
    page.get_by_role("button", name="Plan").click()
    _wait(lambda: app.plan_count > count and app.plan is not None, what="planning after the bad file")
