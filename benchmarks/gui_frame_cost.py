"""What one cloth update costs the browser, per scene element: CPU ms of Chromium's GPU process (software
WebGL, SwiftShader) and renderer process per rendered frame, on the real app page.

One headless Chromium shows the workbench app (in this process) with the bench's 3,000-vertex cloth. For
each variant the scene is changed live (an element hidden, a material or the lights switched), 12 cloth
updates are sent at 2.5 Hz (slow enough for the browser to render each), and the CPU time of Chromium's
processes is divided by the frames the page rendered (``gl.clear`` calls, counted by an init script).
Variants are interleaved round by round in the same session, so that they see the same load; the medians
over the rounds are printed. Usage (from the repository root)::

    python benchmarks/gui_frame_cost.py base,nocloth,nogrid,nopedestal,toon,front,flat,classic --rounds 3

Variants: ``base`` (the app's scene as it is), ``nocloth``/``nogrid``/``nopedestal`` (that element hidden),
``toon``/``flat``/``front`` (the cloth toon-shaded / flat-shaded / single-sided), ``classic`` (the scene
before 2026-12-17's change: viser's two default directional lights, the shaded grid plane, standard
pedestals; the cloth as it is).
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

COUNT_FRAMES_JS = """(() => { window.__frames = 0;
  for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
    const clear = C.prototype.clear;
    C.prototype.clear = function(...a) { window.__frames++; return clear.apply(this, a); };
  } })()"""


def chromium_cpu_s() -> dict:
    import psutil

    out = {"gpu": 0.0, "renderer": 0.0}
    for child in psutil.Process().children(recursive=True):
        try:
            cmd, t = " ".join(child.cmdline()), child.cpu_times()
        except psutil.Error:
            continue
        kind = "gpu" if "--type=gpu-process" in cmd else "renderer" if "--type=renderer" in cmd else None
        if kind:
            out[kind] += t.user + t.system
    return out


def variant_setter(app, cloth):
    from workbench.app import scene as S

    sc = app.server.scene

    def pedestals(**kw):
        for name in ("measured", "simulated"):
            sc.add_cylinder(f"/{name}/pedestal", radius=S.PEDESTAL_RADIUS, height=0.15, color=(125, 125, 135),
                            position=(0.0, 0.0, -0.0755), **kw)

    def grid(visible):
        sc.add_line_segments("/grid", S.grid_segments(0.9, 0.5, 0.05, z=-0.151), colors=(190, 190, 195),
                             thickness=1.0, thickness_units="screen", visible=visible)

    def classic(on):
        sc.configure_default_lights(True if on else False, cast_shadow=False)
        sc.add_light_directional("/light/sun", intensity=0.0 if on else 2.2, position=S.SUN_POSITION)
        grid(not on)
        sc.add_grid("/classic_grid", width=0.9, height=0.5, cell_size=0.05, position=(0.0, 0.0, -0.151),
                    visible=on)
        if on:
            pedestals()
        else:
            pedestals(material="toon3", cast_shadow=False, receive_shadow=False)

    def set_variant(name: str, on: bool) -> None:
        if name == "base":
            return
        if name == "nocloth":
            cloth.visible = not on
        elif name == "nogrid":
            grid(not on)
        elif name == "nopedestal":
            pedestals(material="toon3", cast_shadow=False, receive_shadow=False, visible=not on)
        elif name == "toon":
            cloth.material = "toon3" if on else "standard"
        elif name == "flat":
            cloth.flat_shading = on
        elif name == "front":
            cloth.side = "front" if on else "double"
        elif name == "classic":
            classic(on)
        else:
            raise SystemExit(f"unknown variant {name}")
    return set_variant


def main() -> None:
    from playwright.sync_api import sync_playwright

    from workbench.app.server import WorkbenchApp
    from workbench.bench import gui as G
    from workbench.controller import Controller

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("variants", help="comma-separated variants (see the module docstring)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=12)
    ap.add_argument("--hz", type=float, default=2.5)
    args = ap.parse_args()
    names = args.variants.split(",")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = WorkbenchApp(Controller(), port=port)
    vertices, faces = G.disc_mesh(3000)
    step = [0]

    def update():
        v = vertices.copy()
        v[:, 2] = G._wave(vertices[:, :2], 0.2 * step[0])
        step[0] += 1
        app._on_sim({"vertices": v, "faces": faces, "final": False, "label": f"frame cost {step[0]}"})

    results = {name: [] for name in names}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=G.CHROMIUM, args=G.CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.add_init_script(COUNT_FRAMES_JS)
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_role("button", name="Home", exact=True).wait_for(timeout=60_000)
            app.scene.show_cloth(vertices, faces)
            set_variant = variant_setter(app, app.scene.nodes["simulated/cloth"])
            for _ in range(args.rounds):
                for name in names:
                    set_variant(name, True)
                    for _ in range(3):  # shader compilation of a switched material is start-up, not cost
                        update()
                        time.sleep(1 / args.hz)
                    time.sleep(0.5)
                    f0, c0 = page.evaluate("() => window.__frames"), chromium_cpu_s()
                    for _ in range(args.updates):
                        update()
                        time.sleep(1 / args.hz)
                    time.sleep(0.6)
                    f1, c1 = page.evaluate("() => window.__frames"), chromium_cpu_s()
                    frames = max(f1 - f0, 1)
                    row = {"frames": f1 - f0, "load": round(os.getloadavg()[0], 1),
                           **{f"{k}_ms": round(1000 * (c1[k] - c0[k]) / frames, 1) for k in c1}}
                    results[name].append(row)
                    print(name, row, flush=True)
                    set_variant(name, False)
            browser.close()
    finally:
        app.stop()
    print("variant  gpu ms/frame  renderer ms/frame  (medians)")
    for name, rows in results.items():
        print(f"{name:10s} {np.median([r['gpu_ms'] for r in rows]):8.1f} {np.median([r['renderer_ms'] for r in rows]):12.1f}")


if __name__ == "__main__":
    main()
