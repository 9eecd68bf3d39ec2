"""The emulated frame's command interpreter: ``$`` system commands and the G-code subset a frame needs.

A mixin of :class:`scanner_io.frame.emulator.GrblEmulator`. Supported: ``$$ $I $G $X $H $N=V``; G0 G1 G4
G17 G21 G54 G90 G91 G94, M2 M3 M4 M5 M30, words X Y Z F S P. Error codes follow GRBL 1.1 (1, 2, 3, 4, 5,
20, 22); anything else a real GRBL would accept but a drape frame never sends is ``error:20``.
"""

from __future__ import annotations

import re

from scanner_io.frame import protocol as P

_WORD_RE = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")


class GcodeMixin:
    """Line interpretation for GrblEmulator."""

    def _system(self, line: str) -> str | None:
        if line == "$$":
            for key in sorted(self.settings):
                value = self.settings[key]
                self._write(f"${key}={value:.3f}" if isinstance(value, float) else f"${key}={value}", delay=False)
            return "ok"
        if line == "$I":
            self._write("[VER:1.1h.20190825:drape-frame-emulator]", delay=False)
            self._write(f"[OPT:V,{P.PLANNER_BLOCKS},{P.RX_BUFFER_BYTES}]", delay=False)
            return "ok"
        if line == "$G":
            m = self._modal
            self._write(f"[GC:G{m['motion']} G54 G17 G21 {'G90' if m['absolute'] else 'G91'} G94 "
                        f"{'M3' if self._spindle_on else 'M5'} M9 T0 F{m['feed'] or 0:g} S{m['s']:g}]")
            return "ok"
        if line == "$X":
            with self._lock:
                if self._state == "Alarm":
                    self._state = "Idle"
                    self._write("[MSG:Caution: Unlocked]")
            return "ok"
        if line == "$H":
            if not self.settings[22]:
                return "error:5"
            return self._home()
        m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", line)
        if m:
            key = int(m.group(1))
            if key not in self.settings:
                return "error:3"
            value = float(m.group(2))
            self.settings[key] = value if isinstance(self.settings[key], float) else int(value)
            return "ok"
        return "error:3"

    def _gcode(self, line: str, n: int) -> str | None:
        words = _WORD_RE.findall(line)
        if "".join(a + b for a, b in words) != line:
            leftover = _WORD_RE.sub("", line)
            return "error:1" if leftover and leftover[0].isalpha() else "error:2"
        motion, dwell, axes, spindle = None, False, {}, None
        p_value = None
        m = self._modal
        for letter, value in words:
            v = float(value)
            if letter == "G":
                if v in (0, 1):
                    motion = int(v)
                elif v == 4:
                    dwell = True
                elif v == 90:
                    m["absolute"] = True
                elif v == 91:
                    m["absolute"] = False
                elif v in (17, 21, 54, 94):
                    pass
                else:
                    return "error:20"
            elif letter == "M":
                if v in (3, 4):
                    spindle = True
                elif v == 5:
                    spindle = False
                elif v in (2, 30):
                    spindle = False
                else:
                    return "error:20"
            elif letter in "XYZ":
                axes["XYZ".index(letter)] = v
            elif letter == "F":
                if v <= 0:
                    return "error:4"
                m["feed"] = v
            elif letter == "S":
                if v < 0:
                    return "error:4"
                m["s"] = v
            elif letter == "P":
                p_value = v
            else:
                return "error:20"
        if dwell:
            if p_value is None or p_value < 0:
                return "error:2"
            self._wait_queue_empty()    # G4 waits for all motion to finish: a barrier
            self._sleep_sim(p_value)
            return "ok"
        if spindle is not None:
            self._wait_queue_empty()    # spindle changes are synchronised with motion (laser mode off)
            with self._lock:
                self._spindle_on = spindle
                self._spindle_s = m["s"]
        elif m["s"] and self._spindle_on:
            self._spindle_s = m["s"]
        if motion is not None:
            m["motion"] = motion
        if axes:
            if m["motion"] == 1 and m["feed"] is None:
                return "error:22"
            return self._queue_move(axes, n)
        return "ok"
