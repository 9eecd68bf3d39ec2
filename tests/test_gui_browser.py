"""The workbench in a real browser: Debian's headless Chromium, driven by Playwright, against a real
``workbench serve`` subprocess on a free localhost port.

The page is checked the way a technician sees it: buttons found by their labels, the job status line,
notifications, the scene summary and the rendered pixels of the 3D view. Where another part of the
pipeline is not built yet, the test checks that the button says so in a notification (and fails if the
button fakes a result instead).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
JOB_TIMEOUT_MS = 240_000
FIT_TIMEOUT_MS = 600_000  # a whole `workbench fit` (~50 s of CPU) on a loaded 2-core box, Chromium beside it
CLOTH_RGB = (255, 140, 0)  # workbench.app.scene.CLOTH_COLOUR
SURFACE_RGB = (90, 170, 255)  # workbench.app.scene.SURFACE_COLOUR
TRYON_RGB = ((235, 120, 40), (60, 120, 220))  # workbench.app.tryon_view.GARMENT_COLOURS


def _built(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        message = "Chromium missing: run bash tests/install_browser.sh"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory, shared_data):
    """``workbench serve`` in a subprocess, with one real Cusick drape in its data folder."""
    import dataclasses
    import json

    from sim.params import ClothParams

    data = tmp_path_factory.mktemp("data")
    shutil.copy(shared_data / "cusick_bdp" / "obj" / "Fabric_1_Sample_1_Capture_1.obj", data / "fabric1.obj")
    stiff = ClothParams.from_bending_length(0.035, areal_density=0.2)  # the Try on tab's second fabric
    (data / "stiff.json").write_text(json.dumps({"cloth_params": dataclasses.asdict(stiff)}))
    port = _free_port()
    log = open(tmp_path_factory.mktemp("log") / "serve.log", "w+")
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "serve", "--port", str(port), "--data", str(data),
                             "--work-dir", str(tmp_path_factory.mktemp("work")),
                             "--scale", "0.1",  # 600x400 px virtual cameras: the scan's pipeline, 6x cheaper
                             "--catalogue", str(tmp_path_factory.mktemp("cat") / "catalogue.sqlite")],
                            cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            log.seek(0)
            pytest.fail(f"workbench serve exited with {proc.returncode}:\n{log.read()}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            time.sleep(0.2)
    yield {"url": f"http://127.0.0.1:{port}", "proc": proc, "log": log}
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
    log.close()


_WATCH_CLOTH_JS = """() => {
  window.__cloth = [];
  const seen = new Set();
  const scan = () => {
    for (const e of document.querySelectorAll('p')) {
      const m = e.textContent.match(/^Simulated cloth: update (\\d+), fit batch/);
      if (m && !seen.has(m[1])) {
        seen.add(m[1]);
        const running = [...document.querySelectorAll('strong')].some(s => s.textContent.startsWith('Running: Fit'));
        window.__cloth.push({update: Number(m[1]), text: e.textContent, running});
      }
    }
  };
  new MutationObserver(scan).observe(document.body, {subtree: true, childList: true, characterData: true});
}"""


def _open_page(browser, server):
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    page.goto(server["url"])
    page.get_by_role("button", name="Home", exact=True).wait_for(timeout=120_000)  # a loaded CI box: slow first load
    return page


def _status(page) -> str:
    """The job status line at the top of the panel ("Running: Scan — ...", "Done: Fit — ...")."""
    return page.evaluate("""() => {
        const e = [...document.querySelectorAll('strong')].find(
            e => /^(Running|Done|Failed|Stopped): /.test(e.textContent));
        return e ? e.parentElement.textContent : '';
    }""")


def _run_job(page, tab: str | None, label: str, timeout_ms: int = JOB_TIMEOUT_MS) -> str:
    """Click a job button and wait until its job has finished; returns the final status line."""
    if tab:
        page.get_by_role("tab", name=tab, exact=True).click()
    page.get_by_role("button", name=label, exact=True).click()
    finished = re.compile(rf"^(Done|Failed|Stopped): {re.escape(label)}\b")
    page.wait_for_function(
        """(re) => [...document.querySelectorAll('strong')].some(e => new RegExp(re).test(e.textContent))""",
        arg=finished.pattern, timeout=timeout_ms)
    return _status(page)


def _notified(page, text: str, timeout_ms: int = 10_000) -> bool:
    try:
        page.get_by_text(text).first.wait_for(timeout=timeout_ms)
        return True
    except Exception:  # noqa: BLE001 - playwright TimeoutError
        return False


def _click_stop(page) -> None:
    """Press Stop as a user would: move the pointer off the button just pressed (its hover state and any
    re-layout of the panel settle), bring Stop into view, click. On a loaded 2-core box (two test workers,
    Chromium's software renderer) the panel can take seconds to settle after a job starts."""
    page.mouse.move(5, 5)
    stop = page.get_by_role("button", name="Stop", exact=True)
    stop.scroll_into_view_if_needed(timeout=30_000)
    stop.click(timeout=30_000)


def _close_notifications(page) -> None:
    """Close the notifications (they also close themselves, so the list changes under us)."""
    buttons = page.locator(".mantine-Notification-closeButton")
    for _ in range(30):
        if buttons.count() == 0:
            return
        try:
            buttons.first.click(timeout=2_000)
        except Exception:  # noqa: BLE001 - it closed itself meanwhile
            pass


def _hue_fraction(png: bytes, hue_deg: float, side: str, tol_deg: float = 12.0, right_limit: float = 1.0) -> float:
    """Fraction of saturated pixels of one hue in the left or right half of the page.

    The measured drape stands left of the page centre, the simulated one right of it (scene layout), so
    the halves tell the measured surface (blue) and the simulated cloth (orange) apart. The halves also
    hold other things (the notifications left, the panel right) but none in these hues where checked.
    """
    import cv2

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    w = img.shape[1]
    half = img[:, : w // 2] if side == "left" else img[:, w // 2: w // 2 + int(right_limit * (w - w // 2))]
    if side == "left":
        half = half[:, 320:]  # skip the notification column
    hsv = cv2.cvtColor(half, cv2.COLOR_BGR2HSV).astype(int)
    dh = np.abs(hsv[:, :, 0] * 2 - hue_deg)
    dh = np.minimum(dh, 360 - dh)
    return float(np.mean((dh < tol_deg) & (hsv[:, :, 1] > 90) & (hsv[:, :, 2] > 90)))


def _hue(rgb) -> float:
    import colorsys

    return 360.0 * colorsys.rgb_to_hsv(*(c / 255 for c in rgb))[0]


def _check_job(page, status: str, label: str, module: str) -> None:
    """A finished job either did its work, or (its module not built) said so in a notification."""
    if _built(module):
        assert status.startswith(f"Done: {label}"), status
    else:
        assert status.startswith(f"Failed: {label}"), status
        assert "not built yet" in status
        assert _notified(page, f"{label}: not available")


@pytest.mark.slow
def test_whole_measurement_in_the_browser(browser, server, tmp_path):
    page = _open_page(browser, server)
    shots = Path(os.environ.get("WORKBENCH_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)

    status = _run_job(page, "Data", "Open")
    assert status.startswith("Done: Open"), status
    assert re.search(r"DC \d+\.\d %", status)

    page.get_by_role("tab", name="Rig", exact=True).click()
    assert _run_job(page, None, "Home").startswith("Done: Home")
    assert _run_job(page, None, "Go to level").startswith("Done: Go to level")
    assert _run_job(page, None, "Laser on").startswith("Done: Laser on")
    assert _run_job(page, None, "Capture").startswith("Done: Capture")
    _check_job(page, _run_job(page, None, "Calibrate"), "Calibrate", "scanner_io.calibration")
    page.get_by_role("tab", name="Cameras", exact=True).click()
    frames = page.locator("img").all()
    assert len([f for f in frames if (f.bounding_box() or {}).get("width", 0) > 200]) >= 2  # frames + calibration
    text = page.get_by_text(re.compile(r"^Reprojection error \d+\.\d+ px \(cam 0")).first.inner_text(timeout=10_000)
    assert float(re.search(r"(\d+\.\d+) px", text).group(1)) < 2.0, text
    page.screenshot(path=str(shots / "cameras.png"))
    page.get_by_role("tab", name="Rig", exact=True).click()
    _check_job(page, _run_job(page, None, "Scan"), "Scan", "workbench.runner")
    page.screenshot(path=str(shots / "scan.png"))
    page.evaluate(_WATCH_CLOTH_JS)  # counts the fit's live cloth updates as the page applies them
    _check_job(page, _run_job(page, "Simulate", "Fit", timeout_ms=FIT_TIMEOUT_MS), "Fit", "workbench.commands.fit")
    live = page.evaluate("() => window.__cloth")
    # the cloth node changed (the label goes out in the same message batch as its vertices) at least twice
    # while the fit's own candidates settled, each time while the page showed the Fit running
    assert len(live) >= 2, live
    assert all(entry["running"] for entry in live), live
    # One scan is one capture; discovery needs re-drapes: it must say so (an error a technician can act
    # on), not crash. Discovery itself is covered where a whole sample set is opened (test_controller).
    status = _run_job(page, None, "Discover", timeout_ms=600_000)
    if _built("workbench.commands.discover"):
        assert status.startswith(("Done: Discover", "Failed: Discover")), status
        assert "internal failure" not in status, status
        if status.startswith("Failed"):
            assert _notified(page, "Discover failed")
    else:
        _check_job(page, status, "Discover", "workbench.commands.discover")
    page.get_by_role("tab", name="Plots", exact=True).click()
    page.screenshot(path=str(shots / "plots.png"))

    _close_notifications(page)  # a clean view for the screenshot
    scene = page.locator("text=/^Scene: /").first.inner_text()
    assert "measured surface" in scene and "section point clouds" in scene, scene
    png = page.screenshot(path=str(shots / "workbench.png"))
    assert _hue_fraction(png, _hue(SURFACE_RGB), "left") > 0.005, "the measured surface is not rendered"
    assert "simulated cloth" in scene, scene
    assert _hue_fraction(png, _hue(CLOTH_RGB), "right") > 0.002, "the simulated cloth is not rendered"
    if _built("sim.tryon.tryon"):
        _try_on(page, shots)  # last: it turns the camera to the mannequins
    assert server["proc"].poll() is None, "the server died"
    page.close()


def _try_on(page, shots: Path) -> None:
    """Try on tab after a Fit: the current fit against the stiff parameters JSON of the data folder, on a
    coarse mesh with few steps; both garments on the same body, their hem and nodes in the panel."""
    page.get_by_role("tab", name="Try on", exact=True).click()
    steps = page.get_by_label("Max steps", exact=True)
    steps.fill("300")
    steps.press("Enter")
    status = _run_job(page, None, "Try on")
    assert status.startswith("Done: Try on"), status
    assert "Current fit: hem" in status and "JSON: data" in status, status
    lines = page.get_by_text(re.compile(r"c = \d+\.\d mm → hem \d+ mm, \d+ nodes")).all_inner_texts()
    assert len(lines) == 2 and any(line.startswith("JSON: ") and "c = 35.0 mm" in line for line in lines), lines
    assert all("300 steps" in line for line in lines), lines
    scene = page.locator("text=/^Scene: /").first.inner_text()
    assert "try-on: 2 garments on the same body" in scene, scene
    _close_notifications(page)
    # the first fabric's garment (orange) left of the page centre, the second's (blue) right of it; the
    # blue check stops short of the panel, whose buttons are a similar blue. The camera turns to the
    # mannequins when the job ends: wait for the pixels rather than a fixed time.
    fractions = _wait_for_pixels(page, lambda png: (_hue_fraction(png, _hue(TRYON_RGB[0]), "left"),
                                                    _hue_fraction(png, _hue(TRYON_RGB[1]), "right", right_limit=0.33)),
                                 threshold=0.002)
    page.screenshot(path=str(shots / "tryon.png"))
    assert fractions[0] > 0.002, f"the first garment is not rendered: {fractions}"
    assert fractions[1] > 0.002, f"the second garment is not rendered: {fractions}"


def _wait_for_pixels(page, measure, threshold: float, timeout_s: float = 60.0):
    """Screenshot until every value of ``measure(png)`` exceeds ``threshold`` (or the time is up); returns
    the last values."""
    deadline = time.monotonic() + timeout_s
    while True:
        values = measure(page.screenshot())
        if min(values) > threshold or time.monotonic() > deadline:
            return values


def test_buttons_disable_while_running_and_stop_cancels(browser, server):
    page = _open_page(browser, server)
    page.get_by_role("tab", name="Data", exact=True).click()
    assert _run_job(page, None, "Open").startswith("Done: Open")
    page.get_by_role("tab", name="Simulate", exact=True).click()
    page.get_by_role("button", name="Fit", exact=True).click()  # a fit runs for a minute or more
    page.wait_for_function("""() => [...document.querySelectorAll('strong')].some(
        e => e.textContent.startsWith('Running: Fit'))""", timeout=30_000)
    _click_stop(page)
    page.wait_for_function("""() => [...document.querySelectorAll('strong')].some(
        e => /^(Stopped|Done|Failed): Fit/.test(e.textContent))""", timeout=60_000)
    assert _status(page).startswith("Stopped: Fit"), _status(page)
    for label in ("Simulate", "Fit", "Discover"):
        assert page.get_by_role("button", name=label, exact=True).is_enabled(), label
    assert page.get_by_role("button", name="Stop", exact=True).is_disabled()
    # while a job runs, the job buttons are disabled and Stop is enabled
    page.get_by_role("button", name="Fit", exact=True).click()
    page.wait_for_function("""() => [...document.querySelectorAll('strong')].some(
        e => e.textContent.startsWith('Running: Fit'))""", timeout=30_000)
    for label in ("Simulate", "Fit", "Discover"):
        assert page.get_by_role("button", name=label, exact=True).is_disabled(), label
    _click_stop(page)
    page.wait_for_function("""() => [...document.querySelectorAll('strong')].some(
        e => /^(Stopped|Done|Failed): Fit/.test(e.textContent))""", timeout=60_000)
    assert server["proc"].poll() is None
    page.close()


def test_every_client_sees_the_same_state(browser, server):
    first, second = _open_page(browser, server), _open_page(browser, server)
    first.get_by_role("tab", name="Rig", exact=True).click()
    first.get_by_role("button", name="Jog +", exact=True).click()
    second.wait_for_function("""() => [...document.querySelectorAll('strong')].some(
        e => /^(Done|Failed): Jog \\+/.test(e.textContent))""", timeout=30_000)
    assert _status(second) == _status(first)
    first.close()
    second.close()
