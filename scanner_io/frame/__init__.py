"""The computer-moved frame: GRBL driver, device emulator and an in-process virtual frame.

See docs/hardware.md for the protocol details and the machine-to-pedestal height mapping.
"""

from scanner_io.frame.geometry import FrameGeometry
from scanner_io.frame.grbl import (FrameAlarm, FrameCommandError, FrameDisconnected, FrameError, FrameTimeout,
                                   GrblFrame)
from scanner_io.frame.virtual import VirtualFrame

__all__ = ["FrameGeometry", "GrblFrame", "VirtualFrame", "FrameError", "FrameAlarm", "FrameTimeout",
           "FrameDisconnected", "FrameCommandError"]
