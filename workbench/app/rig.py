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
        self.drape_mesh = drape_mesh
        self._renderer = None

    @classmethod
    def create(cls, kind: str, seed: int = 0, port: str | None = None, cameras: str = "virtual",
               rig_file: str | None = None) -> "RigAdapter":
        rig_mod = need("scanner_io.rig", "load_rig", what="The rig description")
        frame_mod = need("scanner_io.frame", "VirtualFrame", "GrblFrame", "FrameGeometry", what="The frame driver")
        description = rig_mod.load_rig(rig_file)
        geometry = frame_mod.FrameGeometry.from_rig(description)
        if kind == "virtual":
            frame = frame_mod.VirtualFrame(geometry)
        else:
            if not port:
                raise InputError("--rig serial needs --frame-port PATH_OR_URL")
            frame = frame_mod.GrblFrame(port, geometry)
        if cameras != "virtual":
            need("scanner_io.cameras", what=f"Camera backend '{cameras}'")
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
        target = self.frame.position_z_m + dz_m
        self.move_to(target)
        return f"z = {self.frame.position_z_m * 1000:.1f} mm"

    def set_laser(self, on: bool) -> str:
        self.frame.laser(on)
        return f"laser {'on' if on else 'off'}"

    # ------------------------------------------------------------------ cameras
    def set_drape(self, mesh) -> None:
        """The drape the virtual cameras see (the loaded measurement)."""
        self.drape_mesh, self._renderer = mesh, None

    def _virtual(self):
        if self._renderer is None:
            render = need("scanner_io.render", "VirtualRig", what="The virtual rig renderer")
            mesh = self.drape_mesh
            if mesh is None:
                demo = ASSETS / "demo_drape.ply"
                if not demo.is_file():
                    raise InputError("the virtual cameras need a drape: open one in the Data tab first")
                mesh = need("scanner_io.meshio", "load_mesh", what="Mesh loading").load_mesh(demo)
            width = self.description.cameras[0].resolution[0]
            preview = self.description.scaled(min(1.0, PREVIEW_WIDTH / width))
            self._renderer = render.VirtualRig(preview, mesh, seed=self.seed)
        return self._renderer

    def capture(self) -> dict:
        """One frame per camera at the current height, with the detected stripe where detection exists."""
        if self.cameras != "virtual":
            raise InputError("live capture from real cameras is not wired into the GUI yet; use workbench scan")
        z = self.frame.position_z_m
        if z is None:
            raise InputError("the frame position is unknown: press Home first")
        vr = self._virtual()
        images = [vr.render_level(k, z, laser_on=self.laser_on()) for k in range(len(vr.rig.cameras))]
        return {"images": images, "stripes": [detect_stripe(img) for img in images], "z_m": z}

    def calibrate(self, progress) -> dict:
        calibration = need("scanner_io.calibration", "calibrate_camera", what="Calibration")
        vr = self._virtual()
        cams = []
        for k in range(len(vr.rig.cameras)):
            progress(0.1 + 0.8 * k / len(vr.rig.cameras), f"camera {k}")
            image = vr.render_calibration(k)
            cams.append(calibration.calibrate_camera(image, vr.rig, k))
        errors = [c["error_px"] for c in cams]
        return {"cameras": cams, "error_px": float(np.sqrt(np.mean(np.square(errors))))}

    def scan(self, out: Path, levels, ctx, seed: int = 0) -> Path:
        runner = need("workbench.runner", "run_scan", what="Scan (the scan runner)")
        return Path(runner.run_scan(out, frame=self.frame, rig=self.description, drape_mesh=self.drape_mesh,
                                    levels=levels, seed=seed, progress=ctx.progress, cancelled=lambda: ctx.stopped))


def detect_stripe(image):
    """Stripe pixels (N, 2) of one laser-on frame, or None where stripe detection is not built yet."""
    try:
        stripes = need("scanner_io.stripes", "detect_stripe", what="Stripe detection")
    except Unavailable:  # the live view still shows the frame, without the overlay
        return None
    return stripes.detect_stripe(image)
