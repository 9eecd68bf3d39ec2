"""The viser app: wires the controller's events to the panel, scene, images and plots.

All widgets and scene nodes are created on the server (not per client), so every connected browser
sees the same state; notifications go to every client. Nothing here blocks: controller events arrive on
job threads and only update handles, which viser queues for the browsers.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time

import numpy as np
import viser

from workbench.app.images import calibration_mosaic, frames_mosaic
from workbench.app.panels import ControlPanel
from workbench.app.plots import Plots
from workbench.app.scene import SceneView
from workbench.app.tryon_view import show_tryon_side_by_side
from workbench.controller import Controller

NOTIFY_COLOURS = {"info": "blue", "warning": "yellow", "error": "red"}
SIM_MIN_INTERVAL_S = 0.02  # live cloth updates faster than this are dropped (the browser cannot show them)
# The try-on mannequins stand far to the right of the drape test, so that neither view shows the other (a
# body is ~1.4 m tall, a Cusick drape 0.3 m wide); "View try-on" turns a browser's camera to them, "View
# drape test" back.
TRYON_ORIGIN = (4.0, 0.0, -0.15)
VIEWS = {"tryon": ((4.0, -2.6, 1.05), (4.0, 0.0, 0.6)), "drape": ((0.0, -0.62, 0.32), (0.0, 0.0, -0.07))}


class WorkbenchApp:
    """One viser server showing one controller."""

    def __init__(self, controller: Controller, host: str = "127.0.0.1", port: int = 8080, verbose: bool = False):
        self.ctl = controller
        # viser prints its banner on stdout; stdout belongs to --json -, so it goes to stderr
        with contextlib.redirect_stdout(sys.stderr):
            self.server = viser.ViserServer(host=host, port=port, label="Drape workbench", verbose=verbose)
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.notifications: list[dict] = []  # every notification sent, newest last (for tests and the log)
        self.scene = SceneView(self.server)
        self.panel = ControlPanel(self.server, controller, self.notify_client)
        gui = self.server.gui
        with self.panel.cameras_tab:
            gui.add_markdown("**Live frames** (detected stripe in the camera's colour)")
            self.frames_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg", jpeg_quality=80)
            gui.add_markdown("**Calibration** (quad, corners, regression lines)")
            self.calib_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg", jpeg_quality=85)
            self.calib_text = gui.add_markdown("Not calibrated")
        self.plots = Plots(gui, self.panel.plots_tab)
        with gui.add_folder("Scene", order=4, expand_by_default=True):
            self.scene_text = gui.add_markdown("Scene: pedestals only")
            # what the simulated cloth shows now; updated in the same message batch as the cloth itself, so
            # the page (and the browser test) sees each cloth update the browser actually received
            self.cloth_text = gui.add_markdown("Simulated cloth: none yet")
        self.panel.on_view = self.set_view
        self._tryon_handles: dict = {}
        self._last_sim = 0.0
        self._sim_lock = threading.Lock()
        self.updates = {"frames": 0, "sim": 0}
        self._unsubscribe = controller.subscribe(self._on_event)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self) -> None:
        self._unsubscribe()
        with contextlib.redirect_stdout(sys.stderr):
            self.server.stop()

    # ------------------------------------------------------------------ notifications
    def notify_client(self, client, level: str, title: str, body: str) -> None:
        """Show a notification to one client, or to all of them when ``client`` is None."""
        self.notifications.append({"level": level, "title": title, "body": body})
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, color=NOTIFY_COLOURS.get(level),
                                   auto_close_seconds=None if level == "error" else 8.0)
            except Exception:  # noqa: BLE001 - a client that just left
                pass
        if level != "info":
            sys.stderr.write(f"[workbench] {level}: {title}: {body}\n")

    # ------------------------------------------------------------------ events
    def _on_event(self, event: str, payload) -> None:
        handler = getattr(self, f"_on_{event}", None)
        if handler is not None:
            handler(payload)

    def _on_notify(self, note: dict) -> None:
        self.notify_client(None, note["level"], note["title"], note["body"])

    def _on_job(self, job: dict) -> None:
        self.panel.update_job(job)
        if job["name"] == "Scan" and job["status"] != "running":
            self.panel.refresh_lists()  # the new scan is in the catalogue now

    def _on_state(self, state: dict) -> None:
        self.panel.update_state(state)
        session = self.ctl.session
        self.plots.show_dc_history(session.dc_history)

    def _on_frames(self, frames: dict) -> None:
        self.frames_image.image = frames_mosaic(frames)
        self.updates["frames"] += 1

    def _on_calibration(self, calibration: dict) -> None:
        self.calib_image.image = calibration_mosaic(calibration)
        per_cam = ", ".join(f"cam {k}: {c['error_px']:.2f} px" for k, c in enumerate(calibration["cameras"])
                            if c.get("error_px") is not None)
        self.calib_text.content = f"Reprojection error **{calibration['error_px']:.2f} px** ({per_cam})"

    def _on_measured(self, measured: dict) -> None:
        self.scene.show_measured(measured["mesh"], measured["levels"])
        self.plots.show_spectrum(measured["levels"])
        self._scene_changed()

    def _on_surface(self, surface: dict) -> None:
        self.scene.show_surface(surface["mesh"])
        self._scene_changed()

    def _on_sim(self, sim: dict) -> None:
        now = time.monotonic()
        with self._sim_lock:
            # the last state of a settling cloth (final, or "settled" in a batch) is never dropped
            if not (sim.get("final") or sim.get("settled")) and now - self._last_sim < SIM_MIN_INTERVAL_S:
                return
            self._last_sim = now
        first = "simulated/cloth" not in self.scene.nodes
        with self._sim_lock:
            self.updates["sim"] += 1
            n = self.updates["sim"]
        what = "settled" if sim.get("final") else sim.get("label", "settling")
        with self.server.atomic():
            self.scene.show_cloth(sim["vertices"], sim["faces"])
            self.cloth_text.content = f"Simulated cloth: update {n}, {what}"
        if sim.get("final") and sim.get("metrics"):
            self.panel.update_sim(sim["metrics"])
        if first or sim.get("final"):
            self._scene_changed()

    def _on_residuals(self, residuals: dict) -> None:
        self.scene.show_residuals(residuals)
        self.plots.show_residuals(residuals)

    def _on_fit(self, point: dict) -> None:
        if point["iteration"] <= 0:
            self.plots.reset_fit()
        self.plots.add_fit_point(point["iteration"], point["D"])

    def _on_tryon(self, tryon: dict) -> None:
        for handle in self._tryon_handles.values():
            try:
                handle.remove()
            except Exception:  # noqa: BLE001 - already gone
                pass
        self._tryon_handles = show_tryon_side_by_side(self.server, tryon["results"], origin=TRYON_ORIGIN)
        self.panel.update_tryon(tryon)
        for client in list(self.server.get_clients().values()):
            self.set_view(client, "tryon")
        self._scene_changed()

    def set_view(self, client, what: str) -> None:
        """Point one browser's camera at the drape test or the try-on mannequins."""
        position, look_at = VIEWS[what]
        try:
            client.camera.position, client.camera.look_at = position, look_at
        except Exception:  # noqa: BLE001 - a client that just left
            pass

    def _scene_changed(self) -> None:
        names = self.scene.contents()
        groups = {"measured/mesh": "measured mesh", "measured/surface": "measured surface",
                  "simulated/cloth": "simulated cloth"}
        shown = [label for key, label in groups.items() if key in names]
        sections = sum(1 for n in names if n.startswith("measured/section"))
        if sections:
            shown.append(f"{sections} section point clouds")
        garments = sum(1 for name in self._tryon_handles if name.endswith("/garment"))
        if garments:
            shown.append(f"try-on: {garments} garments on the same body")
        self.scene_text.content = "Scene: " + (", ".join(shown) if shown else "pedestals only")


def serve(controller: Controller, host: str = "127.0.0.1", port: int = 8080) -> None:
    """Run the workbench until Ctrl-C."""
    app = WorkbenchApp(controller, host=host, port=port, verbose=False)
    sys.stderr.write(f"workbench: serving on http://{host}:{app.port} (Ctrl-C to stop)\n")
    sys.stderr.flush()

    def _interrupt(signum, frame):
        raise KeyboardInterrupt

    # SIGTERM (service managers, kill) stops as cleanly as Ctrl-C; so does SIGINT where a parent shell
    # started us in the background with SIGINT ignored
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _interrupt)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        if controller.jobs.running:
            controller.stop()
            try:
                controller.wait(10)
            except TimeoutError:
                pass
        app.stop()
        sys.stderr.write("workbench: stopped\n")
