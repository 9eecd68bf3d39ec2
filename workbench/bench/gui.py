"""``workbench bench gui``: camera-frame updates/s and simulated-mesh updates/s that reach one browser.

A real workbench app (viser) runs in this process and a real headless Chromium (Debian's, driven by
Playwright) connects to it. The server pushes updates as fast as it can for a fixed time through the
app's own paths (camera mosaic with stripe overlay and JPEG encoding; cloth vertex updates on the scene
node). Each update carries a sequence number in a text element of the page, sent in the same atomic
batch (for the cloth the app's own "Simulated cloth: update N" line, for the frames a counter); the page
counts the distinct numbers it applies (a MutationObserver), so an update counts only if it reached and
was applied by the browser. The CPU seconds of the server and of Chromium's processes during each
measurement say where an update's cost goes (software WebGL runs in Chromium's GPU process). Updates the browser cannot keep up with are coalesced by
viser (latest wins) and do not count.

Goals (issue 8): >= 5 frames/s and >= 10 mesh updates/s at 3k vertices.
"""

from __future__ import annotations

import os
import socket
import sys
import time

import numpy as np

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
FRAME_HZ = 15.0  # producer rates: a camera preview stream and the solver's live callback
MESH_HZ = 30.0
WARMUP_S = 2.0
GOALS = {"frames_per_s": 5.0, "mesh_updates_per_s": 10.0}

_OBSERVER_JS = """(pattern) => {
  window.__bench = {seen: new Set(), t: []};
  const re = new RegExp(pattern);
  const scan = () => {
    for (const e of document.querySelectorAll('p')) {
      const m = e.textContent.match(re);
      if (m && !window.__bench.seen.has(m[1])) { window.__bench.seen.add(m[1]); window.__bench.t.push(performance.now()); }
    }
  };
  new MutationObserver(scan).observe(document.body, {subtree: true, childList: true, characterData: true});
}"""
# The cloth updates are counted on the app's own "Simulated cloth: update N, ..." line, which WorkbenchApp
# sends in the same atomic message batch as the cloth's vertices; the frames have no such line, so they
# carry a counter of their own.
CLOTH_LINE = r"^Simulated cloth: update (\d+), "


def disc_mesh(n_vertices: int = 3000, radius: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """A triangulated disc (pedestal frame) with about ``n_vertices`` vertices, as a cloth stand-in."""
    import scipy.spatial

    side = int(np.ceil(np.sqrt(n_vertices * 4 / np.pi))) + 2
    g = np.linspace(-radius, radius, side)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= radius][:n_vertices]
    faces = scipy.spatial.Delaunay(xy).simplices
    return np.column_stack([xy, np.zeros(len(xy))]), faces


def _wave(xy: np.ndarray, t: float) -> np.ndarray:
    r, phi = np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])
    return -np.clip(r - 0.09, 0, None) * (0.8 + 0.2 * np.cos(7 * phi + t))


def _push(duration: float, update, server, rate_hz: float, counter=None, prefix: str = "") -> int:
    """Send updates at ``rate_hz`` (a producer such as a camera or the solver's callback) for ``duration``;
    ``counter`` (a markdown element), when given, shows ``"{prefix} {n}"`` in the same message batch."""
    n, t0 = 0, time.monotonic()
    while time.monotonic() < t0 + duration:
        with server.atomic():
            update(n)
            if counter is not None:
                counter.content = f"{prefix} {n}"
        n += 1
        # pace the producer; a flood only fills viser's buffer (coalesced) and starves its sender thread
        time.sleep(max(0.0005, t0 + n / rate_hz - time.monotonic()))
    return n


def _browser_cpu_s() -> dict:
    """CPU seconds so far of this process (the server) and of Chromium's GPU (software WebGL) and
    renderer processes, to tell where an update's cost goes."""
    import psutil

    me = psutil.Process()
    times = me.cpu_times()
    out = {"server": times.user + times.system, "chromium_gpu": 0.0, "chromium_renderer": 0.0,
           "chromium_other": 0.0}
    for child in me.children(recursive=True):
        try:
            cmd, t = " ".join(child.cmdline()), child.cpu_times()
        except psutil.Error:
            continue
        if "chrom" not in cmd:
            continue
        kind = ("chromium_gpu" if "--type=gpu-process" in cmd else
                "chromium_renderer" if "--type=renderer" in cmd else "chromium_other")
        out[kind] += t.user + t.system
    return out


def _measure(page, server, pattern: str, duration: float, update, rate_hz: float, counter=None,
             prefix: str = "") -> dict:
    # Warm up first: the first updates after a page load or a new scene node compile shaders in the
    # browser's software WebGL, which stalls it for a second or two; that is start-up, not throughput.
    _push(WARMUP_S, update, server, rate_hz, counter, f"{prefix}warm")
    page.evaluate(_OBSERVER_JS, pattern)
    time.sleep(0.3)
    cpu0 = _browser_cpu_s()
    sent = _push(duration, update, server, rate_hz, counter, prefix)
    time.sleep(0.5)  # let the last updates arrive
    cpu = {k: v - cpu0[k] for k, v in _browser_cpu_s().items()}
    t = page.evaluate("() => window.__bench.t")
    received = len(t)
    span = (t[-1] - t[0]) / 1000.0 if received > 1 else duration
    return {"producer_hz": rate_hz, "sent": sent, "received": received, "seconds": duration,
            "per_s": (received - 1) / span if received > 1 else 0.0,
            "cpu_s": {k: round(v, 3) for k, v in cpu.items()},
            "cpu_ms_per_received": {k: round(1000 * v / max(received, 1), 1) for k, v in cpu.items()}}


def run(args) -> dict:
    from playwright.sync_api import sync_playwright

    from scanner_io.errors import InputError
    from workbench.app.server import WorkbenchApp
    from workbench.controller import Controller

    quick = getattr(args, "quick", False)
    duration = 2.0 if quick else 5.0
    n_vertices = 3000
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    if not os.path.exists(CHROMIUM):
        raise InputError("the gui benchmark needs Chromium: run bash tests/install_browser.sh")
    app = WorkbenchApp(Controller(), port=port)
    rng = np.random.default_rng(getattr(args, "seed", 0))
    frames = [rng.integers(0, 60, (427, 640), dtype=np.uint8) for _ in range(4)]  # preview size
    stripe = np.column_stack([np.linspace(20, 620, 600), 200 + 40 * np.sin(np.linspace(0, 6, 600))])
    vertices, faces = disc_mesh(n_vertices)
    from workbench.app.images import frames_mosaic

    mosaic = frames_mosaic({"images": frames, "stripes": [stripe] * 4, "z_m": -0.01})
    result = {"vertices": len(vertices), "faces": len(faces), "duration_s": duration,
              "camera_px": [640, 427], "mosaic_px": [mosaic.shape[1], mosaic.shape[0]],
              "load_average_before": os.getloadavg()[0]}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_role("button", name="Home", exact=True).wait_for(timeout=60_000)
            page.get_by_role("tab", name="Cameras", exact=True).click()  # the frames must be on screen

            def frame_update(n):
                for img in frames:
                    img[200:210, :] = (n * 37) % 255  # a changing band so each JPEG differs
                app._on_frames({"images": frames, "stripes": [stripe] * 4, "z_m": -0.01})

            sys.stderr.write("bench gui: camera frames...\n")
            counter = app.server.gui.add_markdown("benchframe -1")
            result["frames"] = _measure(page, app.server, r"^benchframe (\d+)$", duration, frame_update,
                                        getattr(args, "frame_hz", None) or FRAME_HZ, counter, "benchframe")
            counter.remove()
            app.scene.show_cloth(vertices, faces)

            def mesh_update(n):  # what the solver's live callback delivers (the app's own handler)
                v = vertices.copy()
                v[:, 2] = _wave(vertices[:, :2], 0.2 * n)
                app._on_sim({"vertices": v, "faces": faces, "final": False, "label": f"bench, step {n}"})

            sys.stderr.write("bench gui: cloth mesh updates...\n")
            result["mesh"] = _measure(page, app.server, CLOTH_LINE, duration, mesh_update,
                                      getattr(args, "mesh_hz", None) or MESH_HZ)
            browser.close()
    finally:
        app.stop()
    result["load_average_after"] = os.getloadavg()[0]  # other processes share the CPU with the browser
    result["frames_per_s"] = result["frames"]["per_s"]
    result["mesh_updates_per_s"] = result["mesh"]["per_s"]
    result["goals"] = GOALS
    result["meets_goals"] = all(result[k] >= v for k, v in GOALS.items())
    return result
