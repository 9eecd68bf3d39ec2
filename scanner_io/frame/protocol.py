"""GRBL 1.1 protocol vocabulary shared by the driver and the emulator.

Only what a drape frame needs: the banner, ``ok`` / ``error:N`` line responses, unsolicited ``ALARM:N``,
``[MSG:...]`` feedback, the ``<State|MPos:x,y,z|FS:f,s>`` status report and the real-time bytes.
Codes and wording follow the GRBL 1.1 interface documentation (doc/markdown/interface.md upstream).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# Real-time commands: acted on the moment they arrive, never queued and never answered with ``ok``.
STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"
REALTIME_BYTES = frozenset(b"?!~\x18")

BANNER = "Grbl 1.1h ['$' for help]"
BANNER_RE = re.compile(r"^Grbl (\d+\.\d+[a-z]?)\b")
UNLOCK_HINT = "[MSG:'$H'|'$X' to unlock]"
RESET_TO_CONTINUE = "[MSG:Reset to continue]"

# GRBL keeps 128 bytes of serial receive buffer and 15 usable planner blocks (OPT:V,15,128).
RX_BUFFER_BYTES = 128
PLANNER_BLOCKS = 15

ERRORS = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "'$' system command was not recognised or supported",
    4: "negative value received for an expected positive value",
    5: "homing cycle is not enabled via settings",
    9: "G-code locked out during alarm or jog state",
    15: "jog target exceeds machine travel",
    20: "unsupported or invalid G-code command found in block",
    22: "feed rate has not yet been set or is undefined",
    24: "two G-code commands that both require the use of the XYZ axis words were detected",
    33: "the motion command has an invalid target",
}

ALARMS = {
    1: "hard limit triggered; machine position is likely lost, re-homing is highly recommended",
    2: "soft limit: the motion target exceeds machine travel; machine position retained",
    3: "reset while in motion; machine position is likely lost, re-homing is highly recommended",
    4: "probe fail: the probe is not in the expected initial state",
    5: "probe fail: the probe did not contact the workpiece",
    6: "homing fail: reset during active homing cycle",
    7: "homing fail: safety door was opened during homing",
    8: "homing fail: cycle failed to clear limit switch when pulling off",
    9: "homing fail: could not find limit switch within search distance",
}

# Alarms after which GRBL ignores everything but a soft reset (it prints RESET_TO_CONTINUE).
CRITICAL_ALARMS = frozenset({1, 2})


def error_text(code: int) -> str:
    return ERRORS.get(code, "unknown error code")


def alarm_text(code: int) -> str:
    return ALARMS.get(code, "unknown alarm code")


@dataclass(frozen=True)
class Status:
    """One ``<...>`` status report. ``mpos_mm`` is the machine position (mm) as GRBL reports it."""

    state: str                      # Idle, Run, Hold:0, Hold:1, Jog, Alarm, Door:N, Check, Home, Sleep
    mpos_mm: tuple[float, float, float]
    feed_mm_min: float = 0.0
    spindle: float = 0.0
    accessories: str = ""           # "S" spindle (laser) on clockwise, "C" counter-clockwise, "F"/"M" coolant

    @property
    def base_state(self) -> str:
        return self.state.split(":", 1)[0]

    @property
    def laser_on(self) -> bool:
        return "S" in self.accessories or "C" in self.accessories

    def format(self) -> str:
        x, y, z = self.mpos_mm
        text = f"<{self.state}|MPos:{x:.3f},{y:.3f},{z:.3f}|FS:{self.feed_mm_min:.0f},{self.spindle:.0f}"
        if self.accessories:
            text += f"|A:{self.accessories}"
        return text + ">"


_STATUS_RE = re.compile(r"^<([A-Za-z]+(?::\d)?)\|(.*)>$")


def parse_status(line: str) -> Status:
    """Parse a status report line; raise ValueError if it is not one."""
    m = _STATUS_RE.match(line.strip())
    if not m:
        raise ValueError(f"not a GRBL status report: {line!r}")
    fields = dict(part.split(":", 1) for part in m.group(2).split("|") if ":" in part)
    if "MPos" not in fields:
        raise ValueError(f"status report without MPos (set $10=1): {line!r}")
    mpos = tuple(float(v) for v in fields["MPos"].split(","))
    if len(mpos) != 3:
        raise ValueError(f"status report MPos needs three axes: {line!r}")
    feed, spindle = 0.0, 0.0
    if "FS" in fields:
        fs = fields["FS"].split(",")
        feed, spindle = float(fs[0]), float(fs[1]) if len(fs) > 1 else 0.0
    elif "F" in fields:
        feed = float(fields["F"])
    return Status(m.group(1), mpos, feed, spindle, fields.get("A", ""))
