"""The control panel: job status with progress and Stop, rig buttons, data and export, simulation sliders.

Every widget is created on the server's shared GUI, so all connected browsers see and drive the same
state. Callbacks only call the controller; they never do work on the GUI thread.
"""

from __future__ import annotations

import math

from workbench.controller import CLI_EQUIVALENT, Controller

# Labels are part of the product (issue 8) and the browser tests find the buttons by them: keep them exact.
RIG_BUTTONS = ("Home", "Jog +", "Jog −", "Go to level", "Laser on", "Laser off", "Capture", "Calibrate", "Scan")
JOB_BUTTONS = RIG_BUTTONS + ("Fit", "Discover", "Open", "Open scan", "Try on")
NO_FILES = "(no inputs in the data folders)"
NO_SCANS = "(catalogue empty or not available)"

# Slider -> controller parameter, with the display unit conversion (SI inside, mm/deg at the edge).
SLIDERS = (
    # label, param, min, max, step, display = value * scale
    ("Bending length (mm)", "bending_length_m", 5.0, 100.0, 0.5, 1000.0),
    ("Areal density (g/m²)", "areal_density_kg_m2", 40.0, 400.0, 1.0, 1000.0),
    ("Bending anisotropy (warp/weft)", "anisotropy", 1.0, 4.0, 0.05, 1.0),
    ("Anisotropy axis (°)", "axis_deg", 0.0, 180.0, 1.0, 1.0),
)


class ControlPanel:
    """Builds the panel widgets on ``server.gui`` and keeps them in step with the controller state."""

    def __init__(self, server, controller: Controller, notify_client):
        self.server, self.ctl, self._notify_client = server, controller, notify_client
        gui = server.gui
        self.buttons: dict = {}
        self.on_view = lambda client, what: None  # the app sets it: it owns the scene's layout
        self.status = gui.add_markdown("**Idle**", order=0)
        self.progress = gui.add_progress_bar(0.0, order=1, animated=False)
        self.buttons["Stop"] = gui.add_button("Stop", color="red", icon=None, disabled=True, order=2,
                                              hint="cancel the running job")
        self.buttons["Stop"].on_click(lambda _: self.ctl.stop())
        tabs = gui.add_tab_group(order=3)
        with tabs.add_tab("Rig"):
            self._rig_tab(gui)
        with tabs.add_tab("Data"):
            self._data_tab(gui)
        with tabs.add_tab("Simulate"):
            self._sim_tab(gui)
        with tabs.add_tab("Try on"):
            self._tryon_tab(gui)
        self.plots_tab = tabs.add_tab("Plots")
        self.cameras_tab = tabs.add_tab("Cameras")
        self.update_state(self.ctl.snapshot())

    # ------------------------------------------------------------------ tabs
    def _button(self, gui, label: str, callback, hint: str | None = None, **kwargs):
        hint = hint or CLI_EQUIVALENT.get(label)
        button = gui.add_button(label, hint=f"CLI: {hint}" if hint and hint.startswith("workbench") else hint,
                                **kwargs)
        button.on_click(lambda event: self._safe(label, callback, event))
        self.buttons[label] = button
        return button

    def _rig_tab(self, gui) -> None:
        self.rig_status = gui.add_markdown("Rig: offline")
        self._button(gui, "Home", lambda e: self.ctl.home(), hint="home the frame (reference run)")
        self._button(gui, "Jog +", lambda e: self.ctl.jog(+1, self.jog_step.value / 1000.0), hint="move the frame up")
        self._button(gui, "Jog −", lambda e: self.ctl.jog(-1, self.jog_step.value / 1000.0), hint="move the frame down")
        self.jog_step = gui.add_slider("Jog step (mm)", 0.5, 20.0, 0.5, 5.0)
        self.level = gui.add_number("Level", 0, min=0, max=99, step=1)
        self._button(gui, "Go to level", lambda e: self.ctl.go_to_level(int(self.level.value)),
                     hint="move the laser plane to the level above")
        self._button(gui, "Laser on", lambda e: self.ctl.laser(True))
        self._button(gui, "Laser off", lambda e: self.ctl.laser(False))
        self._button(gui, "Capture", lambda e: self.ctl.capture())
        self._button(gui, "Calibrate", lambda e: self.ctl.calibrate())
        self._button(gui, "Scan", lambda e: self.ctl.scan(), hint=f"all levels; CLI: {CLI_EQUIVALENT['Scan']}")

    def _data_tab(self, gui) -> None:
        self.files = gui.add_dropdown("Input file", self._file_options())
        self._button(gui, "Open", lambda e: self._open_file(), hint=f"CLI: {CLI_EQUIVALENT['Open']}")
        self.scans = gui.add_dropdown("Catalogue scan", self._scan_options())
        self._button(gui, "Open scan", lambda e: self._open_scan(), hint="open a scan from the catalogue")
        self._button(gui, "Refresh lists", lambda e: self.refresh_lists(), hint="re-read the data folders")
        gui.add_markdown("**Export**")
        for what, label in (("params", "Export parameters"), ("surface", "Export surface"),
                            ("report", "Export report")):
            self._button(gui, label, lambda e, what=what: self._export(e, what), hint=f"download the {what}")
        self.loaded = gui.add_markdown("Nothing loaded")

    def _sim_tab(self, gui) -> None:
        self.sliders = {}
        for label, param, lo, hi, step, scale in SLIDERS:
            value = min(max(self.ctl.params[param] * scale, lo), hi)
            slider = gui.add_slider(label, lo, hi, step, value, hint="re-simulates live when moved")
            slider.on_update(lambda e, p=param, s=scale: self._safe("Simulate", self._slider_moved, p, s, e))
            self.sliders[param] = (slider, scale)
        self.live = gui.add_checkbox("Re-simulate on slider change", True)
        self._button(gui, "Simulate", lambda e: self.ctl.simulate(self._slider_params()))
        self._button(gui, "Fit", lambda e: self.ctl.fit())
        self._button(gui, "Discover", lambda e: self.ctl.discover())
        self.sim_status = gui.add_markdown("No simulation yet")

    def _tryon_tab(self, gui) -> None:
        from workbench.app import tryon as tryon_mod  # noqa: PLC0415

        gui.add_markdown("Two fabrics on the same body: a garment settled with each fabric's parameters "
                         "(the current fit, the sliders, or a parameters JSON from the data folders).")
        options = self._tryon_options()
        self.tryon_sources = (gui.add_dropdown("Fabric A", options, initial_value=tryon_mod.SOURCE_FIT),
                              gui.add_dropdown("Fabric B", options, initial_value=options[2] if len(options) > 2
                                               else tryon_mod.SOURCE_SLIDERS))
        self.tryon_garment = gui.add_dropdown("Garment", tryon_mod.GARMENTS, initial_value=tryon_mod.DEFAULT_GARMENT)
        self.tryon_spacing = gui.add_slider("Mesh spacing (cm)", 3.0, 8.0, 0.5, tryon_mod.DEFAULT_SPACING_M * 100,
                                            hint="coarser is faster; workbench tryon uses 2 cm")
        self.tryon_steps = gui.add_number("Max steps", tryon_mod.DEFAULT_MAX_STEPS, min=100, max=20000, step=100,
                                          hint="solver steps per garment (1 ms each)")
        self._button(gui, "Try on", lambda e: self.ctl.tryon(
            [d.value for d in self.tryon_sources], garment=self.tryon_garment.value,
            spacing_m=self.tryon_spacing.value / 100.0, max_steps=int(self.tryon_steps.value)))
        self._button(gui, "View try-on", lambda e: self._view(e, "tryon"), hint="turn the view to the mannequins")
        self._button(gui, "View drape test", lambda e: self._view(e, "drape"), hint="turn the view back to the pedestals")
        self.tryon_status = gui.add_markdown("No try-on yet")

    # ------------------------------------------------------------------ callbacks
    def _safe(self, title: str, fn, *args):
        """Run a GUI callback; anything it raises becomes a notification for the client that clicked."""
        event = args[-1] if args else None
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - the server must survive any click
            client = getattr(event, "client", None)
            self._notify_client(client, "error", title, str(exc))
            return None

    def _slider_params(self) -> dict:
        return {param: slider.value / scale for param, (slider, scale) in self.sliders.items()}

    def _slider_moved(self, param, scale, event) -> None:
        # Only a user's drag re-simulates: the server moving a slider (after a fit) has no client.
        if self.live.value and event.client is not None:
            self.ctl.simulate(self._slider_params())

    def _file_options(self) -> tuple[str, ...]:
        return tuple(self.ctl.list_files()) or (NO_FILES,)

    def _scan_options(self) -> tuple[str, ...]:
        try:
            return tuple(self.ctl.list_scans()) or (NO_SCANS,)
        except Exception:  # noqa: BLE001 - the catalogue is optional; an empty list says so
            return (NO_SCANS,)

    def _tryon_options(self) -> tuple[str, ...]:
        from workbench.app import tryon as tryon_mod  # noqa: PLC0415

        return (tryon_mod.SOURCE_FIT, tryon_mod.SOURCE_SLIDERS, *self.ctl.list_param_files())

    def refresh_lists(self) -> None:
        self.files.options = self._file_options()
        self.scans.options = self._scan_options()
        options = self._tryon_options()
        for dropdown in self.tryon_sources:
            value = dropdown.value
            dropdown.options = options
            if value in options:
                dropdown.value = value

    def _view(self, event, what: str) -> None:
        """Turn the clicking browser's camera to the try-on mannequins or back to the drape test."""
        if event is None or event.client is None:
            return
        self.on_view(event.client, what)


    def _open_file(self) -> None:
        if self.files.value == NO_FILES:
            self.ctl.notify("warning", "Open", "no inputs in the data folders: start with --data DIR")
            return
        self.ctl.open_file(self.files.value)

    def _open_scan(self) -> None:
        if self.scans.value == NO_SCANS:
            self.ctl.notify("warning", "Open scan", "the scan catalogue is empty or not built yet")
            return
        self.ctl.open_scan(self.scans.value)

    def _export(self, event, what: str) -> None:
        name, content = self.ctl.export(what)
        target = event.client if event is not None and event.client is not None else self.server
        target.send_file_download(name, content)

    # ------------------------------------------------------------------ state -> widgets
    def update_job(self, job: dict) -> None:
        running = job["status"] == "running"
        pct = 100.0 * job["progress"]
        self.progress.value = float(min(max(pct if math.isfinite(pct) else 0.0, 0.0), 100.0))
        self.progress.animated = running
        text = {"running": "Running", "done": "Done", "failed": "Failed", "cancelled": "Stopped"}[job["status"]]
        detail = job["error"] if job["status"] == "failed" else job["message"]
        self.status.content = f"**{text}: {job['name']}**" + (f" — {detail}" if detail else "")

    def update_state(self, state: dict) -> None:
        busy = state["busy"]
        for label, button in self.buttons.items():
            if label == "Stop":
                button.disabled = not busy
            elif label in JOB_BUTTONS or label == "Simulate":
                button.disabled = busy
        rig = state["rig"]
        z = "—" if rig["z_m"] is None else f"{rig['z_m'] * 1000:.1f} mm"
        level = "—" if rig["level"] is None else str(rig["level"])
        self.rig_status.content = (f"Rig **{rig['kind']}**: {rig['status']}, z = {z}, level {level}, "
                                   f"laser {'on' if rig['laser_on'] else 'off'}"
                                   + (f", {len(rig['levels_z_m'])} levels" if rig["levels_z_m"] else ""))
        self.loaded.content = f"Loaded: **{state['loaded']}**" if state["loaded"] else "Nothing loaded"
        for param, (slider, scale) in self.sliders.items():
            value = min(max(state["params"][param] * scale, slider.min), slider.max)
            if abs(slider.value - value) > 1e-9:
                slider.value = value

    def update_tryon(self, tryon: dict) -> None:
        from workbench.app.tryon import describe  # noqa: PLC0415

        self.tryon_status.content = (f"**{tryon['garment']}** on the default body:\n\n"
                                     + "\n\n".join(describe(r) for r in tryon["results"]))

    def update_sim(self, metrics: dict) -> None:
        dc, nodes = metrics.get("dc_percent"), metrics.get("nodes")
        self.sim_status.content = (f"Simulated: DC **{dc:.1f} %**, {nodes} nodes" if dc is not None
                                   else "Simulated")
