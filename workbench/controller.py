"""The GUI-free controller behind ``workbench serve``: rig state machine, job runner and shared state.

The viser app (``workbench/app``) is a thin view over this class. Every button calls one method here; the
controller runs long work on a background thread (one job at a time, with progress and Stop) and publishes
events that the app turns into scene nodes, images, plots and notifications for *every* connected client.
Nothing here imports viser, so the whole behaviour is testable without a browser.

Errors never escape an action: bad input becomes an ``error`` notification, a capability that another
part of the project has not built yet becomes a ``warning`` notification saying so, and a bug becomes an
``error`` notification plus a traceback on stderr. The server therefore never dies from a click.

Events (``listener(event, payload)``):

``state``        the :meth:`Controller.snapshot` dict (rig, job, what is loaded)
``notify``       ``{"level": "info"|"warning"|"error", "title", "body"}``
``job``          the running job's ``{"name", "status", "progress", "message"}``
``frames``       ``{"images": [HxW or HxWx3 uint8 per camera], "stripes": [(N, 2) px or None], "z_m"}``
``calibration``  ``{"cameras": [{"image", "corners", "quad", "lines", "error_px"}], "error_px"}``
``measured``     ``{"name", "mesh", "levels": [{"z_m", "points", "camera", "a", "b"}], "metrics"}``
``surface``      ``{"mesh"}`` (trimesh) of the measured drape
``sim``          ``{"vertices", "faces", "final", "step", "metrics", "params"}``
``fit``          ``{"iteration", "D", "params"}`` per fitting iteration
``residuals``    ``{"levels": [{"z_m", "rms_mm", "points", "residual_mm"}]}`` measured vs simulated
``tryon``        ``{"garment", "results": [tryon_payload dict per fabric]}`` (:mod:`workbench.app.tryon_view`)
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

from scanner_io.errors import InputError
from workbench.app import adapters
from workbench.app.adapters import Cancelled, Unavailable
from workbench.app.jobs import Busy, Job, JobContext, JobRunner

__all__ = ["Busy", "Cancelled", "Controller", "Job", "JobContext", "JobRunner", "Unavailable"]


# Headless CLI equivalent of each action (DESIGN §5), shown as button hints and in docs/gui.md.
CLI_EQUIVALENT = {
    "Home": "workbench scan --rig serial ... (homes first)",
    "Capture": "workbench scan --out DIR --levels 1",
    "Calibrate": "workbench scan --out DIR (writes calibration.json)",
    "Scan": "workbench scan --out DIR [--rig virtual] [--levels N] [--seed S]",
    "Open": "workbench measure INPUT --json OUT",
    "Simulate": "workbench simulate --bending-length M [--anisotropy R --axis-deg A] --json OUT",
    "Fit": "workbench fit INPUT --json OUT [--seed S]",
    "Discover": "workbench discover INPUT --json OUT [--report DIR] [--seed S]",
    "Try on": "workbench tryon --params FIT.json --garment a-line --length 0.4 --spacing 0.05 --max-steps 1500 --out MESH "
              "(once per fabric)",
}


# ----------------------------------------------------------------------------------------- controller
@dataclasses.dataclass
class RigStatus:
    kind: str = "virtual"
    status: str = "offline"  # offline -> not homed -> ready (a fault returns it to offline)
    z_m: float | None = None
    laser_on: bool = False
    level: int | None = None
    levels_z_m: tuple[float, ...] = ()


@dataclasses.dataclass
class Session:
    """What the workbench currently holds: the measured drape and everything derived from it."""

    name: str | None = None
    source: Path | None = None
    sample_set: Any = None
    capture: int = 0
    mesh: Any = None  # the displayed capture's mesh (None for a scan: sections only)
    measurement: dict | None = None
    levels: list | None = None  # measured sections: [{"z_m", "points", "camera", "a", "b"}]
    surface: Any = None
    calibration: dict | None = None
    sim: dict | None = None
    fit: dict | None = None
    discover: dict | None = None
    tryon: dict | None = None  # the last try-on: {"garment", "results": [...]} (kept across Open)
    fit_history: list = dataclasses.field(default_factory=list)
    dc_history: list = dataclasses.field(default_factory=list)  # (label, dc_percent)


class Controller:
    """State machine of the rig and the jobs, shared by every connected client.

    Args:
        rig: ``"virtual"`` (default, no hardware) or ``"serial"``.
        rig_options: extra options for the rig adapter (``port``, ``cameras``, ``rig_file``).
        data_dirs: the only folders files may be opened from (resolved once, here).
        work_dir: where scans and exports are written.
        seed: random seed for the virtual rig and the fitting.
        fit_args, discover_args: more options for the ``workbench fit`` / ``workbench discover`` the Fit
            and Discover buttons run (none by default: the buttons run the commands' defaults; tests pass a
            smaller search, e.g. ``("--rounds", "1")``, through the same code path).
    """

    def __init__(self, rig: str = "virtual", rig_options: dict | None = None, data_dirs=(),
                 work_dir: str | Path | None = None, seed: int = 0, catalogue: str | Path | None = None,
                 fit_args=(), discover_args=()):
        if rig not in ("virtual", "serial"):
            raise InputError(f"unknown rig '{rig}': use virtual or serial")
        self.rig_kind, self.rig_options, self.seed = rig, dict(rig_options or {}), seed
        self.data_dirs = [_existing_dir(d) for d in data_dirs]
        self.work_dir = Path(work_dir) if work_dir else Path.cwd() / "workbench-session"
        self.catalogue = catalogue
        self.fit_args, self.discover_args = tuple(map(str, fit_args)), tuple(map(str, discover_args))
        self.params = adapters.default_params()
        self.rig_status = RigStatus(kind=rig)
        self.session = Session()
        self._rig = None
        self._listeners: list[Callable[[str, Any], None]] = []
        self._listener_lock = threading.Lock()
        self._pending_sim: dict | None = None
        self.live_preview = True  # frames after every move / laser switch (Capture always takes them)
        self.jobs = JobRunner(self._publish, self._job_finished)

    # ---------------------------------------------------------------- events
    def subscribe(self, listener: Callable[[str, Any], None]) -> Callable[[], None]:
        """Call ``listener(event, payload)`` for every event; returns an unsubscribe function."""
        with self._listener_lock:
            self._listeners.append(listener)
        return lambda: self._listeners.remove(listener) if listener in self._listeners else None

    def _publish(self, event: str, payload: Any) -> None:
        for listener in list(self._listeners):
            try:
                listener(event, payload)
            except Exception:  # noqa: BLE001 - a broken view must not break the job that published
                traceback.print_exc(file=sys.stderr)

    def notify(self, level: str, title: str, body: str) -> None:
        self._publish("notify", {"level": level, "title": title, "body": body})

    def snapshot(self) -> dict:
        s = self.session
        return {
            "rig": dataclasses.asdict(self.rig_status),
            "job": self.jobs.current.as_dict() if self.jobs.current else None,
            "last_job": self.jobs.last.as_dict() if self.jobs.last else None,
            "busy": self.jobs.running,
            "loaded": s.name,
            "has": {"measured": s.levels is not None, "surface": s.surface is not None,
                    "calibration": s.calibration is not None, "sim": s.sim is not None,
                    "fit": s.fit is not None, "discover": s.discover is not None},
            "params": dict(self.params),
            "data_dirs": [str(d) for d in self.data_dirs],
        }

    def _state_changed(self) -> None:
        self._publish("state", self.snapshot())

    # ---------------------------------------------------------------- running actions
    def _start(self, name: str, fn: Callable[[JobContext], Any]) -> Job | None:
        try:
            job = self.jobs.start(name, fn)
        except Busy as exc:
            self.notify("warning", name, str(exc))
            return None
        self._state_changed()
        return job

    def _job_finished(self, job: Job) -> None:
        if job.status == "failed":
            level = "warning" if isinstance(job.result, Unavailable) else "error"
            self.notify(level, f"{job.name} failed" if level == "error" else f"{job.name}: not available",
                        job.error or "")
        elif job.status == "cancelled":
            self.notify("info", job.name, "stopped")
        else:
            self.notify("info", job.name, job.message or "done")
        self._state_changed()
        pending, self._pending_sim = self._pending_sim, None
        if pending is not None and job.name == "Simulate":
            self.simulate(pending)

    def stop(self) -> bool:
        """The Stop button: cancel the running job (a no-op, with a notification, when idle)."""
        if not self.jobs.stop():
            self.notify("info", "Stop", "nothing is running")
            return False
        return True

    def wait(self, timeout: float | None = 60.0) -> Job | None:
        return self.jobs.wait(timeout)

    # ---------------------------------------------------------------- rig
    def _rig_adapter(self):
        if self._rig is None:
            self._rig = adapters.make_rig(self.rig_kind, seed=self.seed, **self.rig_options)
            self.rig_status.levels_z_m = tuple(self._rig.levels_z_m())
            self.rig_status.status = "not homed"
            if self.session.mesh is not None:
                self._rig.set_drape(self.session.mesh, self.session.source)
        return self._rig

    def _rig_job(self, name: str, action: Callable[[Any, JobContext], str | None], preview: bool = False) -> Job | None:
        def job(ctx: JobContext):
            rig = self._rig_adapter()
            try:
                ctx.job.message = action(rig, ctx) or "done"
            finally:
                self.rig_status.z_m = rig.position_z_m()
                self.rig_status.laser_on = rig.laser_on()
            if preview and self.live_preview:
                self._preview(rig, ctx)
        return self._start(name, job)

    def _preview(self, rig, ctx: JobContext) -> None:
        """After a move or a laser switch, show what the cameras now see (the live view of the rig)."""
        try:
            ctx.emit("frames", rig.capture())
        except (InputError, Unavailable):
            pass  # no drape to photograph or no virtual cameras: the move itself succeeded

    def home(self) -> Job | None:
        def action(rig, ctx):
            rig.home()
            self.rig_status.status, self.rig_status.level = "ready", None
            return "frame homed"
        return self._rig_job("Home", action)

    def jog(self, direction: int, step_m: float = 0.005) -> Job | None:
        name = "Jog +" if direction > 0 else "Jog −"
        return self._rig_job(name, lambda rig, ctx: rig.jog(step_m if direction > 0 else -step_m), preview=True)

    def go_to_level(self, level: int) -> Job | None:
        def action(rig, ctx):
            self._require_homed()
            levels = self.rig_status.levels_z_m
            if not 0 <= level < len(levels):
                raise InputError(f"level {level} does not exist: this rig has levels 0..{len(levels) - 1}")
            rig.move_to(levels[level])
            self.rig_status.level = level
            return f"at level {level} (z = {levels[level] * 1000:.1f} mm)"
        return self._rig_job("Go to level", action, preview=True)

    def laser(self, on: bool) -> Job | None:
        return self._rig_job("Laser on" if on else "Laser off", lambda rig, ctx: rig.set_laser(on), preview=True)

    def _require_homed(self) -> None:
        if self.rig_status.status != "ready":
            raise InputError("the frame is not homed: press Home first")

    def capture(self) -> Job | None:
        def action(rig, ctx):
            ctx.progress(0.1, "capturing the four cameras")
            frames = rig.capture()
            ctx.emit("frames", frames)
            return f"captured {len(frames['images'])} cameras"
        return self._rig_job("Capture", action)

    def calibrate(self) -> Job | None:
        def action(rig, ctx):
            result = adapters.calibrate(rig, ctx.progress)
            self.session.calibration = result
            ctx.emit("calibration", result)
            return f"reprojection error {result['error_px']:.2f} px"
        return self._rig_job("Calibrate", action)

    def scan(self, levels: int | None = None) -> Job | None:
        def action(rig, ctx):
            if self.rig_status.status != "ready":
                ctx.progress(0.0, "homing")
                rig.home()
                self.rig_status.status = "ready"
            out = self.work_dir / "scans" / time.strftime("scan-%Y%m%d-%H%M%S")
            scan_dir = adapters.scan(rig, out, levels, ctx, seed=self.seed,
                                     on_frames=lambda frames: self._publish("frames", frames),
                                     catalogue=self.catalogue)
            ctx.progress(0.9, "reconstructing")
            try:
                self._load(ctx, scan_dir, name=scan_dir.name)
            except Unavailable as exc:
                raise Unavailable(f"frames captured into {scan_dir}, but {exc}") from None
            return f"scanned into {scan_dir}"
        return self._rig_job("Scan", action)

    # ---------------------------------------------------------------- data
    def list_files(self) -> dict[str, Path]:
        """Openable inputs in the data folders, keyed by the label the browser shows and sends back."""
        return adapters.list_inputs(self.data_dirs)

    def list_scans(self) -> dict[str, Path]:
        return adapters.list_catalogue(self.catalogue)

    def open_file(self, key: str) -> Job | None:
        """Open an input by its key from :meth:`list_files`; never an arbitrary path from the browser."""
        try:
            path = self._resolve_data_key(key)
        except InputError as exc:
            self.notify("error", "Open", str(exc))
            return None
        return self._start("Open", lambda ctx: self._load(ctx, path, name=key))

    def open_scan(self, key: str) -> Job | None:
        scans = self.list_scans()
        if key not in scans:
            self.notify("error", "Open scan", f"'{key}' is not in the catalogue")
            return None
        return self._start("Open", lambda ctx: self._load(ctx, scans[key], name=key))

    def _resolve_data_key(self, key: str) -> Path:
        files = self.list_files()
        if key not in files:
            raise InputError(f"'{key}' is not a file in the data folders ({', '.join(map(str, self.data_dirs)) or 'none configured'})")
        path = files[key].resolve()
        if not any(path.is_relative_to(d) for d in self.data_dirs):
            raise InputError(f"'{key}' lies outside the data folders")
        return path

    def _load(self, ctx: JobContext, path: Path, name: str) -> str:
        ctx.progress(0.05, f"loading {name}")
        loaded = adapters.load_measured(path, ctx.progress)
        self.session = Session(name=name, source=path, calibration=self.session.calibration,
                               dc_history=self.session.dc_history, tryon=self.session.tryon, **loaded)
        ctx.emit("measured", {"name": name, "mesh": loaded["mesh"], "levels": loaded["levels"],
                              "metrics": loaded["measurement"]})
        for warning in loaded["measurement"].get("warnings", []):  # as `workbench measure` prints them
            self.notify("warning", f"Opened {name}", warning)
        dc = _first_dc(loaded["measurement"])
        if dc is not None:
            self.session.dc_history.append((f"measured {name}", dc))
        if loaded.get("surface") is not None:
            ctx.emit("surface", {"mesh": loaded["surface"]})
        if self._rig is not None and loaded.get("mesh") is not None:
            self._rig.set_drape(loaded["mesh"], path)  # the virtual cameras now see this drape
        ctx.job.message = f"opened {name}" + (f": DC {dc:.1f} %" if dc is not None else "")
        return ctx.job.message

    # ---------------------------------------------------------------- simulation and fitting
    def set_params(self, **params) -> None:
        unknown = set(params) - set(self.params)
        if unknown:
            raise InputError(f"unknown simulation parameter(s): {', '.join(sorted(unknown))}")
        self.params.update({k: float(v) for k, v in params.items()})

    def simulate(self, params: dict | None = None) -> Job | None:
        """Re-simulate with ``params`` (the sliders). A newer request replaces a running simulation."""
        if params:
            self.set_params(**params)
        current = self.jobs.current
        if current is not None and current.name == "Simulate":
            self._pending_sim = dict(self.params)
            self.jobs.stop()
            return None
        params = dict(self.params)

        def job(ctx):
            result = adapters.simulate(params, ctx, seed=self.seed)
            self._set_sim(result, ctx, label="sim")
            return result["metrics"]
        return self._start("Simulate", job)

    def _set_sim(self, result: dict, ctx: JobContext, label: str) -> None:
        self.session.sim = result
        ctx.emit("sim", {**result, "final": True})
        dc = result["metrics"].get("dc_percent")
        if dc is not None:
            self.session.dc_history.append((label, dc))
        if self.session.levels is not None:
            ctx.emit("residuals", adapters.residuals(self.session.levels, result))
        ctx.job.message = (f"DC {dc:.1f} %, {result['metrics'].get('nodes')} nodes" if dc is not None else "done")

    def fit(self) -> Job | None:
        if self.session.sample_set is None:
            self.notify("warning", "Fit", "open or scan a measured drape first")
            return None
        session = self.session

        def job(ctx):
            session.fit_history = []

            def iteration(i, d, params):
                session.fit_history.append((i, d))
                ctx.emit("fit", {"iteration": i, "D": d, "params": params})
            source = adapters.command_input(session.source, session.measurement, self.work_dir)
            result = adapters.fit(source, dict(self.params), ctx, iteration, seed=self.seed, extra_args=self.fit_args)
            session.fit = {k: v for k, v in result.items() if k != "sim"}
            self.params.update({k: float(v) for k, v in result["slider_params"].items() if k in self.params})
            if result.get("sim") is not None:
                self._set_sim(result["sim"], ctx, label="fit")
            quality = result.get("quality", {})
            p = result["params"]
            ctx.job.message = (f"bending length {p['bending_length_m'] * 1000:.1f} mm"
                               + (f", ratio {p['bending_ratio']:.2f}" if p.get("bending_ratio", 1) != 1 else "")
                               + (f"; rms radial error {quality['rms_radial_mm']:.1f} mm"
                                  if "rms_radial_mm" in quality else ""))
            return session.fit
        return self._start("Fit", job)

    def discover(self) -> Job | None:
        if self.session.sample_set is None:
            self.notify("warning", "Discover", "open or scan a measured drape first")
            return None
        session = self.session

        def job(ctx):
            source = adapters.command_input(session.source, session.measurement, self.work_dir)
            result = adapters.discover(source, ctx, seed=self.seed, extra_args=self.discover_args)
            session.discover = result
            verdict = result["verdict"]
            ctx.job.message = f"verdict: {verdict['cause']} (gain {verdict.get('gain', 0):.2f})"
            return result
        return self._start("Discover", job)

    # ---------------------------------------------------------------- virtual fitting
    def list_param_files(self) -> dict[str, Path]:
        """Cloth-parameter JSON files in the data folders, keyed by the label the browser sends back."""
        from workbench.app.tryon import list_param_files  # noqa: PLC0415

        return list_param_files(self.data_dirs)

    def tryon(self, sources=("Sliders", "Sliders"), garment: str | None = None, spacing_m: float | None = None,
              max_steps: int | None = None) -> Job | None:
        """The Try on button: settle one garment per fabric on the same body and show them side by side.

        ``sources`` name where each fabric's parameters come from: ``"Current fit"``, ``"Sliders"``, or a
        label of :meth:`list_param_files` (never a path from the browser). The defaults are the GUI's
        small, fast setting (:mod:`workbench.app.tryon`)."""
        from workbench.app import tryon as tryon_mod  # noqa: PLC0415

        garment = garment or tryon_mod.DEFAULT_GARMENT
        spacing_m = tryon_mod.DEFAULT_SPACING_M if spacing_m is None else float(spacing_m)
        max_steps = tryon_mod.DEFAULT_MAX_STEPS if max_steps is None else int(max_steps)
        try:
            cloths = [self._tryon_params(source) for source in sources]
        except InputError as exc:
            self.notify("error", "Try on", str(exc))
            return None

        def job(ctx):
            results = tryon_mod.run_tryon_pair(cloths, ctx, garment=garment, spacing=spacing_m,
                                               max_steps=max_steps, seed=self.seed)
            for source, result in zip(sources, results):
                result["source"] = source
            self.session.tryon = {"garment": garment, "results": results}
            ctx.emit("tryon", self.session.tryon)
            ctx.job.message = "; ".join(f"{r['source']}: hem {r['hem_circumference_mm']:.0f} mm, "
                                        f"{r['hem_nodes']} nodes" for r in results)
            return self.session.tryon
        return self._start("Try on", job)

    def _tryon_params(self, source: str):
        from workbench.app import tryon as tryon_mod  # noqa: PLC0415

        if source == tryon_mod.SOURCE_FIT:
            return tryon_mod.params_from_fit(self.session.fit, self.work_dir)
        if source == tryon_mod.SOURCE_SLIDERS:
            return tryon_mod.params_from_sliders(self.params)
        files = self.list_param_files()
        if source not in files:
            raise InputError(f"'{source}' is not a parameters file in the data folders")
        path = files[source].resolve()
        if not any(path.is_relative_to(d) for d in self.data_dirs):
            raise InputError(f"'{source}' lies outside the data folders")
        return tryon_mod.params_from_file(path)

    # ---------------------------------------------------------------- export
    def export(self, what: str) -> tuple[str, bytes]:
        """Bytes of an export (``params``, ``surface`` or ``report``) and a file name for the download."""
        return adapters.export(self.session, self.params, what)


def _existing_dir(path) -> Path:
    p = Path(path).expanduser().resolve()
    if not p.is_dir():
        raise InputError(f"data folder {path} does not exist")
    return p


def _first_dc(measurement: dict | None) -> float | None:
    try:
        return float(measurement["summary"]["dc_percent_mean"])
    except (TypeError, KeyError, ValueError):
        return None
