"""The scan runner: plan the levels, home the frame, then per level move, wait for Idle, take laser-off and
laser-on frames from every camera, and store them; finally process the scan.

Level plans (``level_plan``):

- ``hem`` (``workbench scan``'s default): after homing, a coarse **pre-pass** steps the frame down from the top planned level
  by 2 mm, fires the laser once per height and captures one low-resolution preview pair per camera
  (``Camera.capture_preview``), whose stripes, mapped into the plane by the rig description's camera model
  (``levelplan.design_calibration``) and merged, give the angular coverage there; it stops after two
  heights without fabric. Then ``hem_levels`` (20) levels evenly from the top planned level down to the
  lowest height that still hit fabric (``levelplan.levels_to_hem``), processed with the hem curtain on
  2880 bins. On real cusick_bdp drapes this is what gets the DC within 0.5 points
  (benchmarks/results/imaging_accuracy.md, imaging_cli_accuracy.md).
- ``rig`` (the runner's own default, so that existing callers such as the GUI keep their behaviour until
  they ask for ``hem``): the rig's fixed levels (or ``levels_z``), hem curtain on 720 bins; also whenever
  explicit ``levels_z`` are given.

The plan, the pre-pass and the curtain bins are stored in scan.json (``level_plan``, ``prepass``,
``curtain_bins``) before the first level is captured, so a resumed scan uses the same levels and
``process_scan`` the same bins. A scan interrupted during the pre-pass has no levels yet; its resume runs
the pre-pass again. Level and calibration frames are stored as binary PGM (``frame_format``; PNG for a
resumed scan that started with PNG frames): ~50x cheaper to decode than PNG (docs/imaging.md).

Storage is crash-safe by construction: every file goes through :mod:`scanner_io.atomic`, and a level is
marked ``captured`` in scan.json only after all of its frames are on disk. A run that stops for any
reason (ALARM, disconnect, SIGKILL) leaves finished levels marked and the rest ``pending``;
``resume=True`` re-homes and captures only the pending levels. Renders are a pure function of the frame's
confirmed height, so a resumed scan is identical to an uninterrupted one.

Only one scan runs at a time: the runner holds an exclusive ``flock`` on the scan folder and, for a real
frame, on the frame's port (released by the kernel even when the process is killed).

Progress goes to ``progress(event)`` (CLI progress bar, GUI), with ``event`` a dict:
``{"stage": "plan"|"calibration"|"home"|"prepass"|"level"|"process"|"done"|"error", "done": int, "total": int,
"level": int|None, "z_m": float|None, "message": str}``.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import hashlib
import json
import os
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from scanner_io import levelplan
from scanner_io import scanfolder as sf
from scanner_io.atomic import atomic_write_bytes
from scanner_io.cameras import CameraError
from scanner_io.errors import InputError
from scanner_io.frame.geometry import FrameGeometry
from scanner_io.frame.grbl import FrameError

Progress = Callable[[dict], None]

LEVEL_PLANS = ("hem", "rig")
# The hem curtain's angular bins that go with each plan: 2880 resolve the hem between 20 dense levels;
# with the rig's 10 levels they are worse than 720 (benchmarks/results/imaging_accuracy.md).
CURTAIN_BINS = {"hem": 2880, "rig": 720}


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def plan_levels(rig, n: int | None = None, levels_z=None) -> list[float]:
    """The frame heights to scan (m, rounded to GRBL's 1 µm): explicit ``levels_z``, ``n`` heights evenly
    spread over the rig's planned range, or the rig's own levels."""
    if levels_z is not None:
        z = np.asarray(levels_z, float)
    elif n is not None:
        if n < 1:
            raise InputError(f"--levels must be at least 1, got {n}")
        planned = np.asarray(rig.levels_z, float)
        z = np.linspace(planned.max(), planned.min(), int(n)) if n > 1 else planned[:1]
    else:
        z = np.asarray(rig.levels_z, float)
    if z.ndim != 1 or z.size == 0 or not np.all(np.isfinite(z)):
        raise InputError("levels must be a non-empty list of finite heights in metres")
    return [round(float(v), 6) for v in z]


def check_level_plan(level_plan: str, hem_levels: int) -> None:
    if level_plan not in LEVEL_PLANS:
        raise InputError(f"unknown level plan '{level_plan}' (use {' or '.join(LEVEL_PLANS)})")
    if level_plan == "hem" and int(hem_levels) < 2:
        raise InputError(f"the hem plan needs at least 2 levels (top and hem), got --levels {hem_levels}")


def check_out_folder(out: Path, resume: bool) -> None:
    """InputError unless ``out`` can take a new scan (or, with ``resume``, holds one to continue)."""
    out = Path(out)
    existing = (out / sf.SCAN_JSON).is_file()
    if resume:
        if not existing:
            raise InputError(f"nothing to resume: {out} has no {sf.SCAN_JSON}; start the scan without --resume")
        return
    if existing:
        old = sf.read_scan_json(out)
        done = sum(1 for lv in old["levels"] if lv.get("status") == sf.LEVEL_CAPTURED)
        raise InputError(f"{out} already holds a scan ({old.get('status')}, {done}/{len(old['levels'])} "
                         f"levels); pass --resume to continue it, or choose another --out")
    if out.exists() and (not out.is_dir() or any(p.name != ".scan.lock" for p in out.iterdir())):
        raise InputError(f"--out {out} exists and is not an empty folder; choose a new folder")


class ScanLock:
    """An exclusive, non-blocking ``flock`` on a file; the kernel drops it if the process dies."""

    def __init__(self, path: Path, what: str):
        self.path = Path(path)
        self.what = what
        self._fd = None

    def acquire(self) -> "ScanLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
            os.close(fd)
            raise InputError(f"another scan is already running on {self.what}"
                             f"{f' ({holder})' if holder else ''}; wait for it to finish") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def frame_lock_path(port: str, folder: Path) -> Path:
    """Lock file for a frame port: the same device under two names (a by-id link) gets one lock."""
    real = os.path.realpath(port) if "://" not in port else port
    return Path(folder) / f"frame-{hashlib.sha1(real.encode()).hexdigest()[:12]}.lock"


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a frame (kept for callers of the runner's earlier API; frames now go through
    ``scanfolder.encode_frame``)."""
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise CameraError("could not encode a frame as PNG")
    return data.tobytes()


class ScanRunner:
    """Runs one scan into ``out``. ``frame`` is a GrblFrame or VirtualFrame; ``cameras`` are in rig order."""

    def __init__(self, out, *, rig, frame, cameras, levels_z: list[float] | None = None, seed: int = 0,
                 sample: dict | None = None, resume: bool = False, catalogue=None,
                 progress: Progress | None = None, process: bool = True, drape_mesh: str | None = None,
                 extra_locks: list[ScanLock] = (), frame_kind: str = "virtual", log=None,
                 level_plan: str = "rig", hem_levels: int = levelplan.HEM_PLAN_LEVELS,
                 preview_width_px: int = levelplan.PREVIEW_WIDTH_PX, frame_format: str = "pgm"):
        self.out = Path(out)
        self.rig = rig
        self.frame = frame
        self.cameras = list(cameras)
        self.levels_z = levels_z
        # Explicit levels are a fixed plan: nothing to look for first.
        self.level_plan = "rig" if levels_z is not None else level_plan
        check_level_plan(self.level_plan, hem_levels)
        self.hem_levels = int(hem_levels)
        self.preview_width_px = int(preview_width_px)
        if frame_format not in sf.FRAME_FORMATS:
            raise InputError(f"unknown frame format '{frame_format}' (use one of {', '.join(sf.FRAME_FORMATS)})")
        self.frame_format = frame_format
        self.seed = int(seed)
        self.sample = dict(sample or {})
        self.resume = resume
        self.catalogue = catalogue
        self.progress = progress or (lambda event: None)
        self.process = process
        self.drape_mesh = drape_mesh
        self.locks = [ScanLock(self.out / ".scan.lock", f"scan folder {self.out}"), *extra_locks]
        self.frame_kind = frame_kind
        self.log = log or (lambda msg: None)
        self.geometry = getattr(frame, "geometry", None) or FrameGeometry.from_rig(rig)
        self.record: dict | None = None

    # ----------------------------------------------------------------- record keeping
    def _emit(self, stage: str, message: str, level: dict | None = None) -> None:
        rec = self.record or {"levels": []}
        done = sum(1 for lv in rec["levels"] if lv["status"] == sf.LEVEL_CAPTURED)
        self.progress({"stage": stage, "done": done, "total": len(rec["levels"]),
                       "level": None if level is None else level["index"],
                       "z_m": None if level is None else level["z_m"], "message": message})

    def _save(self) -> None:
        self.record["updated"] = _now()
        sf.write_scan_json(self.out, self.record)
        if self.catalogue is not None:
            metrics = None
            if (self.out / sf.METRICS_JSON).is_file() and self.record["status"] == sf.SCAN_PROCESSED:
                metrics = json.loads((self.out / sf.METRICS_JSON).read_text())
            self.catalogue.record(self.out, self.record, metrics)

    def _new_record(self, levels: list[float]) -> dict:
        name = self.sample.get("name") or self.out.resolve().name
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        return {
            "format": sf.SCAN_FORMAT, "id": f"{stamp}-{uuid.uuid4().hex[:8]}", "created": _now(),
            "updated": _now(), "status": sf.SCAN_PLANNED, "seed": self.seed,
            "sample": {"name": name, "sample_diameter_m": self.rig.sample_diameter_m,
                       "pedestal_diameter_m": self.rig.pedestal_diameter_m,
                       "areal_density_kg_m2": self.sample.get("areal_density_kg_m2"),
                       "warp_angle_deg": float(self.sample.get("warp_angle_deg", 0.0))},
            "rig": self.rig.to_dict(),
            "frame": {"kind": self.frame_kind, "port": getattr(self.frame, "url", None), "firmware": None,
                      "geometry": {"z_home_m": self.geometry.z_home_m, "travel_m": self.geometry.travel_m}},
            "cameras": [dict(cam.describe(), index=c) for c, cam in enumerate(self.cameras)],
            "levels": [{"index": k, "z_m": z, "z_confirmed_m": None, "status": sf.LEVEL_PENDING,
                        "captured_at": None} for k, z in enumerate(levels)],
            "calibration_images": False, "checkerboard_views": 0,
            "frame_format": self.frame_format, "level_plan": self.level_plan,
            "curtain_bins": CURTAIN_BINS[self.level_plan], "prepass": None,
            "hem_levels": self.hem_levels if self.level_plan == "hem" else None,
            "drape_mesh": self.drape_mesh, "last_error": None,
        }

    def _prepare(self) -> dict:
        check_out_folder(self.out, self.resume)
        if self.resume:
            record = sf.read_scan_json(self.out)
            planned = [lv["z_m"] for lv in record["levels"]]
            if self.levels_z is not None and [round(z, 6) for z in self.levels_z] != planned:
                raise InputError(f"--resume: the levels asked for differ from those of the scan in {self.out}; "
                                 f"leave out --levels to continue it as planned")
            serials = [c["serial"] for c in record.get("cameras", [])]
            if serials and serials != [cam.serial for cam in self.cameras]:
                raise InputError(f"--resume: the scan in {self.out} was taken with cameras {serials}, now "
                                 f"{[cam.serial for cam in self.cameras]}; resume it with the same cameras")
            if record.get("seed", self.seed) != self.seed:
                raise InputError(f"--resume: the scan in {self.out} used --seed {record.get('seed')}; resume it "
                                 f"with the same seed")
            # The stored plan wins: a resumed scan takes the same levels (and frames in the same format).
            self.level_plan = record.get("level_plan", "rig")
            self.hem_levels = int(record.get("hem_levels") or self.hem_levels)
            self.frame_format = record.get("frame_format", "png")
            self._check_cameras_can_prepass(record)
            removed = sf.remove_temporaries(self.out)
            if removed:
                self.log(f"removed {removed} temporary file(s) left by the interrupted run")
            return record
        record = self._new_record([] if self.level_plan == "hem" else plan_levels(self.rig, levels_z=self.levels_z))
        self._check_cameras_can_prepass(record)
        return record

    def _needs_prepass(self, record: dict) -> bool:
        return record.get("level_plan") == "hem" and not record["levels"]

    def _check_cameras_can_prepass(self, record: dict) -> None:
        if self._needs_prepass(record):
            playback = [cam.spec for cam in self.cameras if getattr(cam, "kind", "") == "folder"]
            if playback:
                raise InputError(f"the hem level plan needs a pre-pass, which playback cameras ({playback[0]}) "
                                 f"cannot take; pass --level-plan rig or --levels-z for playback")

    # ----------------------------------------------------------------- the scan
    def run(self) -> dict:
        created = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        held = []
        try:
            for lock in self.locks:
                held.append(lock.acquire())
            # Real cameras expose together (the four cameras on the frame, paper §2), so a level costs one
            # exposure, not four. Virtual cameras are CPU-bound renders: in parallel they only multiply
            # peak memory (measured: 0.32 -> 0.70 GB at half resolution, no faster on two cores).
            virtual_only = all(getattr(cam, "kind", "") == "virtual" for cam in self.cameras)
            capture_workers = 1 if virtual_only else max(1, len(self.cameras))
            with ThreadPoolExecutor(max_workers=capture_workers, thread_name_prefix="scan-capture") as self._capture, \
                    ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1),
                                       thread_name_prefix="scan-store") as self._pool:
                return self._run_locked()
        except InputError:
            if created and self.record is None:     # rejected before anything was stored: leave no trace
                (self.out / ".scan.lock").unlink(missing_ok=True)
                try:
                    self.out.rmdir()
                except OSError:
                    pass
            raise
        finally:
            for lock in held:
                lock.release()

    def _run_locked(self) -> dict:
        record = self._prepare()
        levels = record["levels"]
        self.geometry.check_levels([lv["z_m"] for lv in levels])
        if self._needs_prepass(record):
            self.geometry.check_levels([max(self.rig.levels_z)])
        elif not sf.pending_levels(record):
            return self._finish_without_frame(record)
        # Bad input (wrong port, not a GRBL device, levels beyond the controller's own travel $132) must
        # fail before anything is written, so connect and check first. A frame the caller already
        # connected (the GUI's) stays connected after the scan.
        self._own_connection = not getattr(self.frame, "connected", False)
        if self._own_connection:
            self.frame.connect()
        try:
            self.geometry.check_levels([lv["z_m"] for lv in levels] or [max(self.rig.levels_z)],
                                       getattr(self.frame, "travel_m", None))
        except InputError:
            if self._own_connection:
                self.frame.close()
            raise
        self.record = record
        # A resumed scan may run on another port (the frame re-enumerated): record where it runs now.
        self.record["frame"].update(kind=self.frame_kind, port=getattr(self.frame, "url", None),
                                    firmware=getattr(self.frame, "version", None))
        if self._needs_prepass(record):
            self._emit("plan", f"hem plan: pre-pass first, then {self.hem_levels} levels to the hem; "
                               f"{len(self.cameras)} cameras")
        else:
            self._emit("plan", f"{len(levels)} levels ({record.get('level_plan', 'rig')} plan), "
                               f"{len(sf.pending_levels(self.record))} to capture, {len(self.cameras)} cameras")
        self.record["status"] = sf.SCAN_SCANNING
        self.record["last_error"] = None
        self._save()
        current = None
        try:
            self._capture_calibration()
            self._emit("home", "homing the frame")
            self.frame.home()
            if self._needs_prepass(self.record):
                self._prepass()
            levels = self.record["levels"]
            for level in levels:
                if level["status"] == sf.LEVEL_CAPTURED:
                    continue
                current = level
                self._capture_level(level)
                current = None
            self.frame.laser(False)
        except (FrameError, CameraError, InputError, KeyboardInterrupt) as exc:
            self._interrupted(exc, current)
            raise
        finally:
            if self._own_connection:
                try:
                    self.frame.close()
                except Exception:  # closing a dead port must not hide the real error
                    pass
        self.record["status"] = sf.SCAN_CAPTURED
        self._save()
        result = {"scan_dir": str(self.out), "id": self.record["id"], "status": self.record["status"],
                  "levels": [{"index": lv["index"], "z_m": lv["z_m"], "status": lv["status"]} for lv in levels]}
        if self.process:
            result["metrics"] = self._process()
        self._emit("done", f"scan {self.record['id']} {self.record['status']}")
        result["status"] = self.record["status"]
        return result

    def _finish_without_frame(self, record: dict) -> dict:
        """Resume of a scan whose levels are all captured (it stopped while processing): process only."""
        self.record = record
        self._emit("plan", "every level is captured; nothing to move")
        result = {"scan_dir": str(self.out), "id": record["id"],
                  "levels": [{"index": lv["index"], "z_m": lv["z_m"], "status": lv["status"]}
                             for lv in record["levels"]]}
        if record["status"] != sf.SCAN_PROCESSED:
            record["status"] = sf.SCAN_CAPTURED
            record["last_error"] = None
            self._save()
            if self.process:
                result["metrics"] = self._process()
        elif self.process:
            result["metrics"] = json.loads((self.out / sf.METRICS_JSON).read_text())
        result["status"] = record["status"]
        self._emit("done", f"scan {record['id']} {record['status']}")
        return result

    def _prepass(self) -> None:
        """The hem pre-pass (see the module notes): coverage at 2 mm steps from the top planned level down,
        then the levels to the hem, stored in scan.json before any level is captured."""
        import time

        t0, c0 = time.perf_counter(), time.process_time()
        width = min(self.preview_width_px, self.rig.cameras[0].resolution[0])
        low = self.rig.scaled(width / self.rig.cameras[0].resolution[0])
        calibs = {c: levelplan.design_calibration(cam) for c, cam in enumerate(low.cameras)}
        azimuth = {c: float(np.arctan2(cam.position[1], cam.position[0])) for c, cam in enumerate(low.cameras)}
        r_max = 0.5 * self.rig.sample_diameter_m + 0.01
        # Lowest height the pre-pass may visit: the rig's travel and the controller's own ($132).
        travel = min(self.geometry.travel_m, getattr(self.frame, "travel_m", None) or np.inf)
        z_limit = max(float(self.rig.travel_z[0]), self.geometry.z_home_m - travel)
        top = float(max(self.rig.levels_z))

        def coverage_at(z: float) -> float:
            self._emit("prepass", f"pre-pass: z = {z * 1000:.1f} mm")
            self.frame.move_to(self.geometry.quantise(z))
            self.frame.wait_idle()
            shots = {}
            for laser_on in (False, True):
                self.frame.laser(laser_on)
                shots[laser_on] = list(self._capture.map(
                    lambda c: self.cameras[c].capture_preview(low.cameras[c].resolution, laser_on=laser_on),
                    range(len(self.cameras))))
            self.frame.laser(False)
            frames = [(c, shots[True][c], shots[False][c]) for c in range(len(self.cameras))]
            return levelplan.coverage_from_frames(frames, calibs, azimuth, r_max, self.frame.position_z_m)

        pre = levelplan.prepass(coverage_at, top, z_limit)
        pre.seconds = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}
        info = dict(pre.to_dict(), preview_px=list(low.cameras[0].resolution), calibration="design")
        if pre.hem_low_z is None:
            # Nothing hangs in the laser below the top level: scan the rig's levels as a fixed plan.
            self.log("warning: the pre-pass saw no fabric below the top level; scanning the rig's levels")
            z = plan_levels(self.rig)
            self.record["curtain_bins"] = CURTAIN_BINS["rig"]
        else:
            z = plan_levels(self.rig, levels_z=levelplan.levels_to_hem(self.rig.levels_z, pre, self.hem_levels))
        self.record["prepass"] = info
        self.record["levels"] = [{"index": k, "z_m": v, "z_confirmed_m": None, "status": sf.LEVEL_PENDING,
                                  "captured_at": None} for k, v in enumerate(z)]
        self.geometry.check_levels(z, getattr(self.frame, "travel_m", None))
        self._save()
        low_txt = "none" if pre.hem_low_z is None else f"{pre.hem_low_z * 1000:.1f} mm"
        self._emit("plan", f"pre-pass: {len(pre.heights_z)} heights, hem bottom {low_txt}; {len(z)} levels "
                           f"from {z[0] * 1000:.1f} to {z[-1] * 1000:.1f} mm")

    def _interrupted(self, exc: BaseException, level: dict | None) -> None:
        # After a frame fault GRBL has already cut the spindle (laser) output, or the frame is gone;
        # otherwise (camera failure, Stop) switch the laser off ourselves.
        if isinstance(exc, KeyboardInterrupt):
            # Ctrl-C on a moving frame: stop it now (feed hold + reset); the resumed scan re-homes anyway.
            try:
                self.frame.emergency_stop()
            except Exception:  # noqa: BLE001 - best effort; the interrupt is what gets reported
                pass
        elif not isinstance(exc, FrameError):
            try:
                self.frame.laser(False)
            except Exception:  # noqa: BLE001 - best effort; the original error is what gets reported
                pass
        state = self.frame.state_dict() if hasattr(self.frame, "state_dict") else None
        self.record["status"] = sf.SCAN_INTERRUPTED
        self.record["last_error"] = {"message": str(exc) or type(exc).__name__, "type": type(exc).__name__,
                                     "level": None if level is None else level["index"], "frame_state": state,
                                     "at": _now()}
        self._save()
        self._emit("error", str(exc), level)

    def _capture_calibration(self) -> None:
        if self.record.get("calibration_images"):
            return
        views = int(self.rig.checkerboard.get("views", 0)) if hasattr(self.rig, "checkerboard") else 0
        self._emit("calibration", f"calibration frames: element and {views} checkerboard views per camera")

        def one_camera(item) -> bool:
            c, cam = item
            image = cam.capture_calibration()
            if image is not None:
                atomic_write_bytes(sf.calibration_image(self.out, c, self.frame_format),
                                   sf.encode_frame(image, self.frame_format))
            for j in range(views):
                board = cam.capture_checkerboard(j)
                if board is None:
                    return False
                atomic_write_bytes(sf.checkerboard_image(self.out, c, j, self.frame_format),
                                   sf.encode_frame(board, self.frame_format))
            return True

        complete = all(self._capture.map(one_camera, enumerate(self.cameras)))
        self.record["calibration_images"] = True
        self.record["checkerboard_views"] = views if complete else 0
        self._save()

    def _capture_level(self, level: dict) -> None:
        k = level["index"]
        self._emit("level", f"level {k}: moving to z = {level['z_m'] * 1000:.1f} mm", level)
        self.frame.move_to(level["z_m"])
        self.frame.wait_idle()
        frames = {}
        # Laser-off first, then laser-on: a pair per camera at the same frame position.
        for laser_on in (False, True):
            self.frame.laser(laser_on)
            shots = self._capture.map(lambda cam: cam.capture(level=k, laser_on=laser_on), self.cameras)
            for c, image in enumerate(shots):
                frames[(c, laser_on)] = image
        self.frame.laser(False)

        def store(item) -> None:
            (c, laser_on), image = item
            atomic_write_bytes(sf.level_image(self.out, k, c, laser_on, self.frame_format),
                               sf.encode_frame(image, self.frame_format))

        list(self._pool.map(store, frames.items()))
        level["z_confirmed_m"] = self.frame.position_z_m
        level["status"] = sf.LEVEL_CAPTURED
        level["captured_at"] = _now()
        self._save()
        self._emit("level", f"level {k} captured at z = {level['z_confirmed_m'] * 1000:.3f} mm", level)

    def _process(self) -> dict | None:
        try:
            from scanner_io.pipeline import process_scan
        except ImportError:
            self.log("note: scanner_io.pipeline is not available; the scan is captured but not processed")
            return None
        self._emit("process", "processing: calibration, stripes, sections, surface, metrics")
        # process_scan takes the curtain bins that go with the plan from scan.json ("curtain_bins")
        metrics = process_scan(self.out, progress=lambda message: self._emit("process", str(message)))
        self.record["status"] = sf.SCAN_PROCESSED
        self._save()
        return metrics
