"""Cameras: one interface, several backends, matched to rig positions by serial number.

Backends (camera spec on the command line, DESIGN §5):

- ``virtual``        the virtual rig's cameras; each frame is rendered at the frame's *confirmed* height
                     and with the frame's *confirmed* laser state, so the emulated frame drives the images;
- ``folder:DIR``     playback of stored frames (a scan folder or its ``images/`` folder);
- ``opencv:INDEX``   a USB camera through OpenCV VideoCapture;
- ``gphoto2:SERIAL`` a DSLR through libgphoto2 (optional extra: ``pip install 'drape-workbench[gphoto2]'``),
                     such as the paper's Canon cameras.

Every camera has a ``serial``; :func:`open_cameras` puts camera ``c`` of the rig where the camera whose
serial equals ``rig.cameras[c].serial`` is, whatever order USB enumerated them in.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from scanner_io import scanfolder
from scanner_io.errors import InputError

SPEC_HELP = "use virtual, folder:DIR, opencv:INDEX or gphoto2:SERIAL"


class CameraError(RuntimeError):
    """A camera failed while capturing (not bad input)."""


class Camera:
    """Base class. ``capture(level, laser_on)`` returns one 2-D grey frame (uint8 or uint16)."""

    kind = "camera"

    def __init__(self, serial: str, spec: str):
        self.serial = str(serial)
        self.spec = spec
        self.exposure_s: float | None = None
        self.position: int | None = None     # rig position, set by open_cameras

    def set_exposure(self, seconds: float) -> None:
        if not seconds > 0:
            raise InputError(f"exposure must be positive, got {seconds!r} s")
        self.exposure_s = float(seconds)

    def capture(self, level: int, laser_on: bool) -> np.ndarray:
        raise NotImplementedError

    def capture_calibration(self) -> np.ndarray | None:
        """The calibration element in the laser plane, if this backend can provide it."""
        return None

    def capture_checkerboard(self, view: int) -> np.ndarray | None:
        return None

    def close(self) -> None:
        pass

    def describe(self) -> dict:
        return {"serial": self.serial, "backend": self.kind, "spec": self.spec, "exposure_s": self.exposure_s}


def as_grey(image: np.ndarray) -> np.ndarray:
    """Colour frames become grey (the laser is red, but the stripe finder works on intensity)."""
    if image is None:
        raise CameraError("camera returned no image")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype not in (np.uint8, np.uint16):
        raise CameraError(f"camera returned {image.dtype} pixels; expected 8- or 16-bit")
    return image


# ----------------------------------------------------------------------------------------- virtual
class VirtualCamera(Camera):
    """Camera ``index`` of a :class:`scanner_io.render.VirtualRig`, looking from a frame.

    The height and laser state come from ``frame`` (its last confirmed values), never from the caller:
    what is photographed is where the frame says it is.
    """

    kind = "virtual"

    def __init__(self, virtual_rig, index: int, frame, serial: str | None = None):
        serial = serial if serial is not None else virtual_rig.rig.cameras[index].serial
        super().__init__(serial, "virtual")
        self.vr = virtual_rig
        self.index = int(index)
        self.frame = frame

    def capture(self, level: int, laser_on: bool) -> np.ndarray:
        z = self.frame.position_z_m
        if z is None:
            raise CameraError("the frame has not confirmed a position yet (home it and wait for Idle)")
        if bool(self.frame.laser_on) != bool(laser_on):
            raise CameraError(f"asked for a laser-{'on' if laser_on else 'off'} frame but the frame reports "
                              f"the laser {'on' if self.frame.laser_on else 'off'}")
        return self.vr.render_level(camera=self.index, frame_z=z, laser_on=bool(self.frame.laser_on))

    def capture_calibration(self) -> np.ndarray:
        return self.vr.render_calibration(camera=self.index)

    def capture_checkerboard(self, view: int) -> np.ndarray:
        return self.vr.render_checkerboard(camera=self.index, view=view)


# ----------------------------------------------------------------------------------------- folder
class FolderCamera(Camera):
    """Playback of camera ``index``'s stored frames (scan-folder file names, scanner_io/scanfolder.py)."""

    kind = "folder"

    def __init__(self, folder: Path, index: int, serial: str):
        super().__init__(serial, f"folder:{folder}")
        self.folder = Path(folder)      # the scan folder, i.e. the parent of images/
        self.index = int(index)

    def _read(self, path: Path) -> np.ndarray:
        path = scanfolder.find_frame(path)  # .pgm or .png, whichever the folder holds
        if not path.is_file():
            raise InputError(f"playback folder {self.folder} has no {path.relative_to(self.folder)}")
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise InputError(f"cannot decode image {path}")
        return as_grey(image)

    def capture(self, level: int, laser_on: bool) -> np.ndarray:
        return self._read(scanfolder.level_image(self.folder, level, self.index, laser_on))

    def capture_calibration(self) -> np.ndarray | None:
        path = scanfolder.find_frame(scanfolder.calibration_image(self.folder, self.index))
        return self._read(path) if path.is_file() else None

    def capture_checkerboard(self, view: int) -> np.ndarray | None:
        path = scanfolder.find_frame(scanfolder.checkerboard_image(self.folder, self.index, view))
        return self._read(path) if path.is_file() else None


def folder_cameras(folder: str, rig) -> list[FolderCamera]:
    """Every camera stored in a playback folder. Serials come from its scan.json; without one, the file
    names' camera numbers are taken to be rig positions."""
    root = Path(folder).expanduser()
    if root.name == scanfolder.IMAGES and not (root / scanfolder.IMAGES).is_dir():
        root = root.parent
    images = root / scanfolder.IMAGES
    if not images.is_dir():
        raise InputError(f"camera spec folder:{folder}: no {scanfolder.IMAGES}/ folder with stored frames there")
    indices = sorted({int(p.name.split("_cam")[1].split("_")[0]) for fmt in scanfolder.FRAME_FORMATS
                      for p in images.glob(f"L*_cam*_laser-*.{fmt}")})
    if not indices:
        raise InputError(f"camera spec folder:{folder}: {images} holds no L??_cam?_laser-on/off.png frames")
    serials = {}
    meta = root / scanfolder.SCAN_JSON
    if meta.is_file():
        try:
            record = json.loads(meta.read_text())
            for cam in record.get("cameras", []):
                serials[int(cam["index"])] = str(cam["serial"])
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"camera spec folder:{folder}: cannot read camera serials from {meta}: {exc}") from None
    cams = []
    for i in indices:
        if i in serials:
            serial = serials[i]
        elif rig is not None and i < len(rig.cameras):
            serial = rig.cameras[i].serial
        else:
            serial = f"folder-cam{i}"
        cams.append(FolderCamera(root, i, serial))
    return cams


# ----------------------------------------------------------------------------------------- OpenCV
def v4l2_serial(index: int) -> str | None:
    """The USB serial number of /dev/video{index}, read from sysfs (Linux), or None."""
    device = Path(f"/sys/class/video4linux/video{index}/device")
    for candidate in (device / ".." / "serial", device / "serial"):
        try:
            text = candidate.read_text().strip()
        except OSError:
            continue
        if text:
            return text
    return None


class OpenCVCamera(Camera):
    """A USB camera through ``cv2.VideoCapture``. Exposure is set manually (auto exposure off)."""

    kind = "opencv"
    FLUSH_FRAMES = 4    # V4L2 keeps a few frames queued; drop them so the frame is taken after the laser switch

    def __init__(self, index: int):
        self.index = int(index)
        self._cap = cv2.VideoCapture(self.index)
        if not self._cap.isOpened():
            raise InputError(f"camera spec opencv:{index}: no camera could be opened at index {index}")
        serial = v4l2_serial(self.index) or f"opencv:{self.index}"
        super().__init__(serial, f"opencv:{index}")

    def set_exposure(self, seconds: float) -> None:
        super().set_exposure(seconds)
        # V4L2 through OpenCV: AUTO_EXPOSURE 1 = manual, and EXPOSURE counts 100 µs units.
        self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)
        if not self._cap.set(cv2.CAP_PROP_EXPOSURE, seconds * 1e4):
            raise CameraError(f"camera opencv:{self.index} refused exposure {seconds:g} s")

    def capture(self, level: int, laser_on: bool) -> np.ndarray:
        for _ in range(self.FLUSH_FRAMES):
            self._cap.grab()
        ok, image = self._cap.read()
        if not ok:
            raise CameraError(f"camera opencv:{self.index} (serial {self.serial}) returned no frame")
        return as_grey(image)

    def close(self) -> None:
        self._cap.release()


# ----------------------------------------------------------------------------------------- gphoto2
class GPhoto2Camera(Camera):
    """A DSLR through libgphoto2's Python binding (optional). Found by its ``serialnumber`` setting."""

    kind = "gphoto2"

    def __init__(self, serial: str):
        try:
            import gphoto2 as gp
        except ImportError:
            raise InputError("camera spec gphoto2:...: the gphoto2 backend is an optional extra; install it "
                             "with: pip install 'drape-workbench[gphoto2]' (needs libgphoto2)") from None
        self._gp = gp
        super().__init__(serial, f"gphoto2:{serial}")
        self._camera = None
        for name, addr in gp.Camera.autodetect():
            cam = gp.Camera()
            port_info = gp.PortInfoList()
            port_info.load()
            cam.set_port_info(port_info[port_info.lookup_path(addr)])
            cam.init()
            try:
                found = cam.get_single_config("serialnumber").get_value()
            except gp.GPhoto2Error:
                found = None
            if found == serial:
                self._camera = cam
                break
            cam.exit()
        if self._camera is None:
            raise InputError(f"camera spec gphoto2:{serial}: no connected camera has serial number {serial}")

    def set_exposure(self, seconds: float) -> None:
        super().set_exposure(seconds)
        widget = self._camera.get_single_config("shutterspeed")
        choices = [widget.get_choice(i) for i in range(widget.count_choices())]

        def as_seconds(text: str) -> float:
            try:
                num, _, den = text.partition("/")
                return float(num) / float(den) if den else float(num)
            except ValueError:
                return float("inf")

        best = min(choices, key=lambda c: abs(np.log(as_seconds(c) / seconds)) if as_seconds(c) > 0 else 1e9)
        widget.set_value(best)
        self._camera.set_single_config("shutterspeed", widget)

    def capture(self, level: int, laser_on: bool) -> np.ndarray:
        gp = self._gp
        path = self._camera.capture(gp.GP_CAPTURE_IMAGE)
        data = self._camera.file_get(path.folder, path.name, gp.GP_FILE_TYPE_NORMAL).get_data_and_size()
        image = cv2.imdecode(np.frombuffer(memoryview(data), np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise CameraError(f"camera gphoto2:{self.serial} produced an image OpenCV cannot decode "
                              f"(set the camera to JPEG)")
        return as_grey(image)

    def close(self) -> None:
        self._camera.exit()


# ----------------------------------------------------------------------------------------- opening
def parse_camera_specs(text: str | list[str]) -> list[tuple[str, str]]:
    """``"virtual"`` / ``"folder:DIR,opencv:0"`` -> [(kind, argument), ...]; InputError if unknown."""
    items = text if isinstance(text, list) else [s for s in str(text).split(",")]
    specs = []
    for raw in items:
        item = raw.strip()
        if not item:
            raise InputError(f"empty camera spec in '{text}'; {SPEC_HELP}")
        kind, sep, arg = item.partition(":")
        if kind == "virtual" and not sep:
            specs.append(("virtual", ""))
        elif kind == "folder" and arg:
            specs.append(("folder", arg))
        elif kind == "opencv" and arg:
            if not arg.isdigit():
                raise InputError(f"camera spec '{item}': INDEX must be a whole number (opencv:0)")
            specs.append(("opencv", arg))
        elif kind == "gphoto2" and arg:
            specs.append(("gphoto2", arg))
        else:
            raise InputError(f"unknown camera spec '{item}'; {SPEC_HELP}")
    return specs


def open_cameras(specs, rig, frame=None, virtual_rig=None, exposure_s: float | None = None) -> list[Camera]:
    """Open every camera the specs name and return them in rig order, matched by serial number."""
    parsed = parse_camera_specs(specs)
    found: list[Camera] = []
    for kind, arg in parsed:
        if kind == "virtual":
            if virtual_rig is None:
                raise InputError("camera spec 'virtual' needs the virtual rig (a drape mesh to render)")
            found += [VirtualCamera(virtual_rig, i, frame) for i in range(len(rig.cameras))]
        elif kind == "folder":
            found += folder_cameras(arg, rig)
        elif kind == "opencv":
            found.append(OpenCVCamera(int(arg)))
        elif kind == "gphoto2":
            found.append(GPhoto2Camera(arg))
    by_serial: dict[str, Camera] = {}
    for cam in found:
        if cam.serial in by_serial:
            raise InputError(f"two cameras report serial number {cam.serial} ({by_serial[cam.serial].spec} and "
                             f"{cam.spec}); each rig position needs its own camera")
        by_serial[cam.serial] = cam
    ordered = []
    for c, rc in enumerate(rig.cameras):
        cam = by_serial.pop(rc.serial, None)
        if cam is None:
            for other in found:
                other.close()
            raise InputError(f"no camera with serial {rc.serial} for rig position {c} (found: "
                             f"{', '.join(sorted(x.serial for x in found)) or 'none'}); fix the camera specs or "
                             f"the serials in the rig description")
        cam.position = c
        exposure = exposure_s
        raw_cams = getattr(rig, "raw", {}).get("cameras", [])
        if exposure is None and c < len(raw_cams):
            exposure = raw_cams[c].get("exposure_s")
        if exposure:
            cam.set_exposure(float(exposure))
        ordered.append(cam)
    for extra in by_serial.values():   # unmatched cameras are not part of this rig
        extra.close()
    return ordered
