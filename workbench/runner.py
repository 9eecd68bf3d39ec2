"""The scan runner: plan the levels, home the frame, then per level move, wait for Idle, take laser-off and
laser-on frames from every camera, and store them; finally process the scan.

Storage is crash-safe by construction: every file goes through :mod:`scanner_io.atomic`, and a level is
marked ``captured`` in scan.json only after all of its frames are on disk. A run that stops for any
reason (ALARM, disconnect, SIGKILL) leaves finished levels marked and the rest ``pending``;
``resume=True`` re-homes and captures only the pending levels. Renders are a pure function of the frame's
confirmed height, so a resumed scan is identical to an uninterrupted one.

Only one scan runs at a time: the runner holds an exclusive ``flock`` on the scan folder and, for a real
frame, on the frame's port (released by the kernel even when the process is killed).

Progress goes to ``progress(event)`` (CLI progress bar, GUI), with ``event`` a dict:
``{"stage": "plan"|"calibration"|"home"|"level"|"process"|"done"|"error", "done": int, "total": int,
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

from scanner_io import scanfolder as sf
from scanner_io.atomic import atomic_write_bytes
from scanner_io.cameras import CameraError
from scanner_io.errors import InputError
from scanner_io.frame.geometry import FrameGeometry
from scanner_io.frame.grbl import FrameError

Progress = Callable[[dict], None]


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
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise CameraError("could not encode a frame as PNG")
    return data.tobytes()


class ScanRunner:
    """Runs one scan into ``out``. ``frame`` is a GrblFrame or VirtualFrame; ``cameras`` are in rig order."""

    def __init__(self, out, *, rig, frame, cameras, levels_z: list[float] | None = None, seed: int = 0,
                 sample: dict | None = None, resume: bool = False, catalogue=None,
                 progress: Progress | None = None, process: bool = True, drape_mesh: str | None = None,
                 extra_locks: list[ScanLock] = (), frame_kind: str = "virtual", log=None):
        self.out = Path(out)
        self.rig = rig
        self.frame = frame
        self.cameras = list(cameras)
        self.levels_z = levels_z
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
            removed = sf.remove_temporaries(self.out)
            if removed:
                self.log(f"removed {removed} temporary file(s) left by the interrupted run")
            return record
        return self._new_record(plan_levels(self.rig, levels_z=self.levels_z))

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
        if not sf.pending_levels(record):
            return self._finish_without_frame(record)
        # Bad input (wrong port, not a GRBL device, levels beyond the controller's own travel $132) must
        # fail before anything is written, so connect and check first. A frame the caller already
        # connected (the GUI's) stays connected after the scan.
        self._own_connection = not getattr(self.frame, "connected", False)
        if self._own_connection:
            self.frame.connect()
        try:
            self.geometry.check_levels([lv["z_m"] for lv in levels], getattr(self.frame, "travel_m", None))
        except InputError:
            if self._own_connection:
                self.frame.close()
            raise
        self.record = record
        # A resumed scan may run on another port (the frame re-enumerated): record where it runs now.
        self.record["frame"].update(kind=self.frame_kind, port=getattr(self.frame, "url", None),
                                    firmware=getattr(self.frame, "version", None))
        self._emit("plan", f"{len(levels)} levels, {len(sf.pending_levels(self.record))} to capture, "
                           f"{len(self.cameras)} cameras")
        self.record["status"] = sf.SCAN_SCANNING
        self.record["last_error"] = None
        self._save()
        current = None
        try:
            self._capture_calibration()
            self._emit("home", "homing the frame")
            self.frame.home()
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
                atomic_write_bytes(sf.calibration_image(self.out, c), encode_png(image))
            for j in range(views):
                board = cam.capture_checkerboard(j)
                if board is None:
                    return False
                atomic_write_bytes(sf.checkerboard_image(self.out, c, j), encode_png(board))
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
            atomic_write_bytes(sf.level_image(self.out, k, c, laser_on), encode_png(image))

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
        metrics = process_scan(self.out, progress=lambda message: self._emit("process", str(message)))
        self.record["status"] = sf.SCAN_PROCESSED
        self._save()
        return metrics
