"""The rig behind the Rig tab: a frame (in-process virtual, or GRBL over serial) plus four cameras.

On the virtual rig the cameras are :class:`scanner_io.render.VirtualRig` renderings of the drape that is
loaded (or the shipped demo drape), at a reduced preview resolution so the live view stays interactive;
a scan renders at the rig's full resolution through the scan runner.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanner_io.errors import InputError
from workbench.app.adapters import Unavailable, need

ASSETS = Path(__file__).resolve().parents[2] / "assets"
PREVIEW_WIDTH = 640  # px: live frames are rendered this wide


class RigAdapter:
    """Frame + cameras with the small interface the controller needs."""

    def __init__(self, description, frame, cameras: str = "virtual", seed: int = 0, drape_mesh=None):
        self.description, self.frame, self.cameras, self.seed = description, frame, cameras, seed
        self.drape_mesh, self.drape_path = drape_mesh, None
        self._renderer = None
        self._preview = None

    @classmethod
    def create(cls, kind: str, seed: int = 0, port: str | None = None, cameras: str = "virtual",
               rig_file: str | None = None, scale: float = 1.0) -> "RigAdapter":
        rig_mod = need("scanner_io.rig", "load_rig", what="The rig description")
        frame_mod = need("scanner_io.frame", "VirtualFrame", "GrblFrame", "FrameGeometry", what="The frame driver")
        need("scanner_io.cameras", "open_cameras", what="The camera backends")
        if not 0 < scale <= 1:
            raise InputError(f"camera resolution scale must be in (0, 1], got {scale}")
        description = rig_mod.load_rig(rig_file)
        if scale != 1.0:
            description = description.scaled(scale)
        geometry = frame_mod.FrameGeometry.from_rig(description)
        if kind == "virtual":
            frame = frame_mod.VirtualFrame(geometry)
        else:
            if not port:
                raise InputError("--rig serial needs --frame-port PATH_OR_URL")
            frame = frame_mod.GrblFrame(port, geometry)
        frame.connect()
        return cls(description, frame, cameras=cameras, seed=seed)

    # ------------------------------------------------------------------ frame
    def levels_z_m(self) -> list[float]:
        return [float(z) for z in self.description.levels_z]

    def position_z_m(self) -> float | None:
        return self.frame.position_z_m

    def laser_on(self) -> bool:
        return bool(self.frame.laser_on)

    def home(self) -> None:
        self.frame.home()

    def move_to(self, z_m: float) -> None:
        self.frame.move_to(z_m)
        self.frame.wait_idle()

    def jog(self, dz_m: float) -> str:
        if self.frame.position_z_m is None:
            raise InputError("the frame position is unknown: press Home first")
        self.move_to(self.frame.position_z_m + dz_m)
        return f"z = {self.frame.position_z_m * 1000:.1f} mm"

    def set_laser(self, on: bool) -> str:
        self.frame.laser(on)
        return f"laser {'on' if on else 'off'}"

    # ------------------------------------------------------------------ cameras
    def set_drape(self, mesh, path=None) -> None:
        """The drape the virtual cameras see (the loaded measurement)."""
        self.drape_mesh, self.drape_path = mesh, path
        self._renderer = self._preview = None

    def _mesh(self):
        if self.drape_mesh is None:
            demo = ASSETS / "demo_drape.ply"
            if not demo.is_file():
                raise InputError("the virtual cameras need a drape: open one in the Data tab first")
            self.drape_mesh = need("scanner_io.meshio", "load_mesh", what="Mesh loading").load_mesh(demo)
            self.drape_path = demo
        return self.drape_mesh

    def virtual_rig(self, preview: bool = False):
        """The renderer at the scan resolution, or (``preview``) at a live-view resolution."""
        render = need("scanner_io.render", "VirtualRig", what="The virtual rig renderer")
        if preview:
            if self._preview is None:
                width = self.description.cameras[0].resolution[0]
                rig = self.description.scaled(min(1.0, PREVIEW_WIDTH / width))
                self._preview = render.VirtualRig(rig, self._mesh(), seed=self.seed)
            return self._preview
        if self._renderer is None:
            self._renderer = render.VirtualRig(self.description, self._mesh(), seed=self.seed)
        return self._renderer

    def open_cameras(self):
        cameras = need("scanner_io.cameras", "open_cameras", what="The camera backends")
        vr = self.virtual_rig() if "virtual" in self.cameras else None
        return cameras.open_cameras(self.cameras, self.description, frame=self.frame, virtual_rig=vr)

    def capture(self) -> dict:
        """One frame per camera at the current height (live-view resolution), with the detected stripe."""
        if self.cameras != "virtual":
            raise InputError("live capture from real cameras is not wired into the GUI yet; use workbench scan")
        z = self.frame.position_z_m
        if z is None:
            raise InputError("the frame position is unknown: press Home first")
        vr = self.virtual_rig(preview=True)
        on = self.laser_on()
        images, stripes = [], []
        for k in range(len(vr.rig.cameras)):
            image = vr.render_level(k, z, laser_on=on)
            images.append(image)
            stripes.append(detect_stripe(image, vr.render_level(k, z, laser_on=False)) if on else None)
        return {"images": images, "stripes": stripes, "z_m": z}

    def calibrate(self, progress) -> dict:
        """The paper's calibration (Eq. 1-4) of every camera on its image of the calibration element."""
        calibration = need("scanner_io.calibration", "calibrate_camera", "element_edge_points",
                           "regression_corners", what="Calibration")
        cams = self.open_cameras()
        out = []
        for k, cam in enumerate(cams):
            progress(0.05 + 0.9 * k / len(cams), f"camera {k}: detecting the element")
            image = cam.capture_calibration()
            if image is None:
                raise InputError(f"camera {k} ({cam.serial}) cannot take a calibration image")
            spec = self.description.cameras[k]
            result = calibration.calibrate_camera(spec, self.description.calibration_element, image, method="paper")
            x, yt, yb = calibration.element_edge_points(image)
            _, lines = calibration.regression_corners(np.c_[x, yt], np.c_[x, yb])  # the lines, for drawing
            corners = np.asarray(result.corners_px)
            out.append({"image": image, "corners": corners, "quad": corners,
                        "lines": _line_segments(lines, x), "error_px": float(result.info["edge_rms_px"]),
                        "calibration": result.to_dict()})
        return {"cameras": out, "error_px": float(np.sqrt(np.mean([c["error_px"] ** 2 for c in out])))}

    def scan(self, out: Path, levels, ctx, seed: int = 0, on_frames=None, catalogue=None) -> Path:
        """All levels through the scan runner (the same code as ``workbench scan``), honouring Stop.

        The level plan is ``workbench scan``'s default, ``hem``: a pre-pass finds the hem, then ``levels``
        (default 20) levels from the top level down to it; ``levels=1`` is the top level alone (rig plan),
        as ``workbench scan --levels 1`` does.
        """
        runner = need("workbench.runner", "ScanRunner", "plan_levels", what="Scan (the scan runner)")
        levelplan = need("scanner_io.levelplan", "HEM_PLAN_LEVELS", what="The hem level plan")
        from workbench.app.adapters import Cancelled  # noqa: PLC0415

        if levels == 1:
            level_plan, hem_levels, levels_z = "rig", levelplan.HEM_PLAN_LEVELS, runner.plan_levels(self.description, n=1)
        else:
            level_plan, hem_levels, levels_z = "hem", int(levels or levelplan.HEM_PLAN_LEVELS), None
        cams = self.open_cameras()
        if on_frames is not None:
            cams = _tap_cameras(cams, self.frame, on_frames)

        def progress(event: dict) -> None:
            # Stop becomes an InputError inside the runner, which then records the scan as interrupted
            total = event.get("total") or 1
            try:
                ctx.progress(0.05 + 0.8 * (event.get("done") or 0) / total, event.get("message", ""))
            except Cancelled:
                raise _ScanStopped("stopped by the user") from None

        cat = None
        if catalogue is not None:
            cat = need("workbench.catalogue", "Catalogue", what="The scan catalogue").Catalogue(catalogue)
        scan = runner.ScanRunner(out, rig=self.description, frame=self.frame, cameras=cams, levels_z=levels_z,
                                 level_plan=level_plan, hem_levels=hem_levels,
                                 seed=seed, progress=progress, drape_mesh=str(self.drape_path or ""),
                                 catalogue=cat, frame_kind="virtual" if self.cameras == "virtual" else "serial")
        try:
            result = scan.run()
        except _ScanStopped:
            raise Cancelled() from None
        finally:
            for cam in cams:
                cam.close()
            if cat is not None:
                cat.close()
        return Path(result["scan_dir"])


class _Tap:
    """A camera that also hands its laser-on frames to the live view (the scan runner sees no difference)."""

    def __init__(self, camera, index: int, group: "_FrameGroup"):
        self._camera, self._index, self._group = camera, index, group

    def __getattr__(self, name):
        return getattr(self._camera, name)

    def capture(self, level: int, laser_on: bool):
        image = self._camera.capture(level=level, laser_on=laser_on)
        self._group.add(self._index, image, laser_on)
        return image


class _FrameGroup:
    """Collects one laser-on frame per camera, then emits them together, downscaled for the browser."""

    def __init__(self, n: int, frame, on_frames):
        self.n, self.frame, self.on_frames = n, frame, on_frames
        self.images: dict = {}
        self.dark: dict = {}  # laser-off frames: the runner takes them first, at the same height

    def add(self, index: int, image, laser_on: bool) -> None:
        import cv2  # noqa: PLC0415

        scale = min(1.0, PREVIEW_WIDTH / image.shape[1])
        small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else image
        (self.images if laser_on else self.dark)[index] = small
        if len(self.images) == self.n:
            images = [self.images[k] for k in range(self.n)]
            stripes = [detect_stripe(images[k], self.dark.get(k)) for k in range(self.n)]
            self.images, self.dark = {}, {}
            self.on_frames({"images": images, "stripes": stripes, "z_m": self.frame.position_z_m})


def _tap_cameras(cams, frame, on_frames):
    group = _FrameGroup(len(cams), frame, on_frames)
    return [_Tap(cam, k, group) for k, cam in enumerate(cams)]


class _ScanStopped(InputError):
    """Raised inside the scan runner's progress callback: the runner records the scan as interrupted
    (so ``workbench scan --resume`` can finish it) and the job ends as stopped."""


def _line_segments(lines: dict, x: np.ndarray) -> list:
    """Regression lines y = a x + b as image segments over the element's columns, for drawing."""
    x0, x1 = float(np.min(x)), float(np.max(x))
    return [((x0, a * x0 + b), (x1, a * x1 + b)) for a, b in lines.values()]


def detect_stripe(on, off=None):
    """Stripe centre pixels (N, 2) of a laser-on frame (minus its laser-off frame), or None when stripe
    detection is not built yet or finds nothing."""
    try:
        stripes = need("scanner_io.stripes", "stripe_points", what="Stripe detection")
    except Unavailable:  # the live view still shows the frame, without the overlay
        return None
    try:
        return stripes.stripe_points(on, off).uv
    except (InputError, stripes.FrameProblem):
        return None
