"""An in-process frame with no serial port, for the plain virtual rig.

It has the same interface as :class:`scanner_io.frame.grbl.GrblFrame` (connect, home, move_to, wait_idle,
laser, close, position_z_m, laser_on) and confirms heights on GRBL's 1 µm grid, so a scan on the virtual rig
and a scan over serial against the emulator see exactly the same frame heights.
"""

from __future__ import annotations

from scanner_io.frame.geometry import FrameGeometry
from scanner_io.frame.protocol import Status


class VirtualFrame:
    url = "virtual"

    def __init__(self, geometry: FrameGeometry | None = None, log=None):
        self.geometry = geometry or FrameGeometry()
        self.position_z_m: float | None = None
        self.laser_on = False
        self.homed = False
        self.version = "virtual"
        self._target_mm = 0.0
        self._mpos_mm = 0.0
        self.last_status: Status | None = None
        self.connected = False

    @property
    def travel_m(self) -> float:
        return self.geometry.travel_m

    def connect(self) -> "VirtualFrame":
        self.connected = True
        return self

    def close(self) -> None:
        self.connected = False

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc):
        self.close()

    def status(self) -> Status:
        self.last_status = Status("Idle", (0.0, 0.0, self._mpos_mm), 0.0, 0.0, "S" if self.laser_on else "")
        return self.last_status

    def home(self) -> Status:
        self._target_mm = self._mpos_mm = -1.0      # GRBL's default pull-off from the home switch
        self.homed = True
        return self.wait_idle()

    def move_to(self, z_m: float) -> None:
        self.geometry.check_levels([z_m], self.travel_m)
        self._target_mm = float(f"{self.geometry.to_machine_mm(z_m):.3f}")

    def wait_idle(self) -> Status:
        self._mpos_mm = self._target_mm
        status = self.status()
        self.position_z_m = self.geometry.to_pedestal_m(self._mpos_mm)
        return status

    def laser(self, on: bool) -> None:
        self.laser_on = bool(on)

    def emergency_stop(self) -> None:
        self.laser_on = False

    def state_dict(self) -> dict:
        return {"port": "virtual", "firmware": "virtual", "state": "Idle", "mpos_mm": [0.0, 0.0, self._mpos_mm],
                "z_m": self.position_z_m, "laser_on": self.laser_on, "homed": self.homed}
