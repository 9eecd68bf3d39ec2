"""Driver for the drape frame's GRBL 1.1 motion controller, over pyserial's ``serial_for_url``.

Streaming is send-response: one line is sent and its ``ok``/``error:N`` awaited before the next, which is
the protocol's most reliable mode and fast enough for a handful of moves per level. ``ok`` only means
that GRBL accepted a line, so :meth:`GrblFrame.wait_idle` sends ``G4 P0`` (answered only once the planner
is empty) and then confirms ``Idle`` with a ``?`` status report; only then does the driver record the
confirmed position that cameras may use.

Failures: a port that cannot be opened or a device that is not GRBL is bad input
(:class:`~scanner_io.errors.InputError`); a fault while running (lost response after retries, ``ALARM``,
``error:N``, disconnect) raises a :class:`FrameError` subclass that carries the last known frame state.
"""

from __future__ import annotations

import re
import termios
import time
from typing import Callable

import serial

from scanner_io.errors import InputError
from scanner_io.frame import protocol as P
from scanner_io.frame.geometry import FrameGeometry


class FrameError(RuntimeError):
    """The frame failed while running. ``state`` is the last status report seen (or None)."""

    def __init__(self, message: str, state: P.Status | None = None):
        super().__init__(message)
        self.state = state

    def describe_state(self) -> str:
        s = self.state
        if s is None:
            return "frame state unknown"
        return f"frame state {s.state}, machine Z {s.mpos_mm[2]:.3f} mm, laser {'on' if s.laser_on else 'off'}"


class FrameTimeout(FrameError):
    pass


class FrameDisconnected(FrameError):
    pass


class FrameAlarm(FrameError):
    """``ALARM:code`` from the frame; ``code`` is None when the frame was found in Alarm without one."""

    def __init__(self, code: int | None, state: P.Status | None = None, during: str = ""):
        self.code = code
        where = f" during '{during}'" if during else ""
        if code is None:
            text = f"the frame is in the Alarm state{where}; home it ($H) or unlock it ($X)"
        else:
            text = f"frame ALARM:{code}{where}: {P.alarm_text(code)}"
        super().__init__(text, state)


class FrameCommandError(FrameError):
    def __init__(self, code: int, line: str, state: P.Status | None = None):
        self.code = code
        self.line = line
        super().__init__(f"frame rejected '{line}' with error:{code} ({P.error_text(code)})", state)


# Lines that may be resent after a lost response without changing the outcome (absolute mode only).
_IDEMPOTENT = re.compile(r"^(G90|G21|G4 P0|M5|M3( S[\d.]+)?|G[01]( [XYZF][-\d.]+)+|\$X|\$H|\$\$|\$I|\$G|\?)$")


class GrblFrame:
    """A GRBL frame. Use as a context manager or call :meth:`connect` / :meth:`close`.

    ``position_z_m`` and ``laser_on`` are the last *confirmed* values (from an Idle status report and an
    acknowledged barrier), which is what the virtual cameras read.
    """

    def __init__(self, url: str, geometry: FrameGeometry | None = None, *, baudrate: int = 115200,
                 timeout_s: float = 2.0, retries: int = 2, banner_timeout_s: float = 3.0,
                 motion_timeout_s: float = 300.0, laser_power: float = 1000.0,
                 log: Callable[[str], None] | None = None):
        self.url = url
        self.geometry = geometry or FrameGeometry()
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries
        self.banner_timeout_s = banner_timeout_s
        self.motion_timeout_s = motion_timeout_s
        self.laser_power = laser_power
        self.log = log or (lambda msg: None)
        self._ser = None
        self._buf = bytearray()
        self.version: str | None = None
        self.settings: dict[int, float] = {}
        self.last_status: P.Status | None = None
        self.position_z_m: float | None = None
        self.laser_on = False
        self.homed = False
        self.messages: list[str] = []

    # ----------------------------------------------------------------- connection
    def connect(self) -> "GrblFrame":
        """Open the port, soft-reset, check the banner and read the settings ($$)."""
        self.close()
        try:
            self._ser = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.02,
                                              write_timeout=self.timeout_s)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise InputError(f"cannot open frame port '{self.url}': {exc}; check --port "
                             f"(a device path such as /dev/ttyUSB0, or a pyserial URL)") from None
        self._buf.clear()
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, termios.error, AttributeError):
            pass
        self._write(P.SOFT_RESET)
        seen = self._await_banner()
        if seen is None:
            self.close()
            raise InputError(f"the device at '{self.url}' is not a GRBL frame: no 'Grbl 1.1' banner within "
                             f"{self.banner_timeout_s:g} s after a reset")
        self.version = seen
        if not self.version.startswith("1.1"):
            self.log(f"warning: frame firmware is Grbl {self.version}; this driver targets 1.1")
        self.settings = self._read_settings()
        # The driver reads machine positions in millimetres: status reports must carry MPos ($10 bit 0)
        # and report mm ($13=0). Changing them writes the controller's EEPROM, so say so.
        if int(self.settings.get(10, 1)) & 1 == 0:
            self.log("frame: setting $10=1 (status reports with machine position)")
            self.send("$10=1")
        if int(self.settings.get(13, 0)) != 0:
            self.log("frame: setting $13=0 (report millimetres, not inches)")
            self.send("$13=0")
        device_travel = self.settings.get(132)
        if device_travel is not None and device_travel < self.geometry.travel_m * 1000 - 1e-6:
            self.log(f"note: frame's $132 = {device_travel:g} mm is less than the rig's travel "
                     f"{self.geometry.travel_m * 1000:g} mm; using the frame's")
        self.status()
        return self

    @property
    def connected(self) -> bool:
        return self._ser is not None

    @property
    def travel_m(self) -> float:
        """Usable travel: the smaller of the rig's and the controller's ($132)."""
        device = self.settings.get(132)
        return self.geometry.travel_m if device is None else min(self.geometry.travel_m, device / 1000.0)

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError, termios.error):
                pass
        self._ser = None

    def reconnect(self, attempts: int = 5, delay_s: float = 0.5) -> "GrblFrame":
        """Close and reopen the same port (it may reappear under a by-id link after a USB glitch)."""
        self.close()
        last = None
        for _ in range(attempts):
            try:
                return self.connect()
            except InputError as exc:
                last = exc
                time.sleep(delay_s)
        raise FrameDisconnected(f"could not reconnect to the frame at '{self.url}': {last}", self.last_status)

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc):
        self.close()

    # ----------------------------------------------------------------- low level I/O
    def _write(self, data: bytes) -> None:
        if self._ser is None:
            raise FrameDisconnected(f"frame at '{self.url}' is not connected", self.last_status)
        try:
            self._ser.write(data)
            self._ser.flush()
        except (serial.SerialException, OSError, termios.error) as exc:
            raise FrameDisconnected(f"lost the connection to the frame at '{self.url}' ({exc}); check the "
                                    f"cable and power, then rerun with --resume", self.last_status) from None

    def _read_line(self, deadline: float) -> str | None:
        """Next complete line (without CR/LF), or None at the deadline."""
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                raw = bytes(self._buf[:nl])
                del self._buf[:nl + 1]
                line = raw.decode(errors="replace").strip()
                if line:
                    return line
                continue
            if time.monotonic() >= deadline:
                return None
            try:
                chunk = self._ser.read(max(1, self._ser.in_waiting or 0))
            except (serial.SerialException, OSError, termios.error, TypeError, AttributeError) as exc:
                raise FrameDisconnected(f"lost the connection to the frame at '{self.url}' ({exc}); check "
                                        f"the cable and power, then rerun with --resume",
                                        self.last_status) from None
            if chunk:
                self._buf += chunk

    def _await_banner(self) -> str | None:
        deadline = time.monotonic() + self.banner_timeout_s
        while True:
            line = self._read_line(deadline)
            if line is None:
                return None
            m = P.BANNER_RE.match(line)
            if m:
                # Drain the [MSG:...] lines that may follow the banner.
                end = time.monotonic() + 0.1
                while (extra := self._read_line(end)) is not None:
                    self._dispatch_unsolicited(extra, "reset")
                return m.group(1)

    def _dispatch_unsolicited(self, line: str, during: str) -> None:
        """Handle a line that is not the response we wait for; raise on ALARM or an unexpected reset."""
        if line.startswith("ALARM:"):
            code = int(line.split(":", 1)[1])
            self.homed = False
            self.laser_on = False
            state = self._try_status()
            raise FrameAlarm(code, state, during)
        if line.startswith("<"):
            try:
                self.last_status = P.parse_status(line)
            except ValueError:
                pass
        elif line.startswith("["):
            self.messages.append(line)
            self.log(f"frame: {line}")
        elif P.BANNER_RE.match(line) and during != "reset":
            self.homed = False
            self.laser_on = False
            raise FrameError(f"the frame reset itself during '{during}' (power glitch or watchdog); "
                             f"rerun with --resume", self.last_status)

    def _try_status(self) -> P.Status | None:
        try:
            self._write(P.STATUS_QUERY)
            deadline = time.monotonic() + min(self.timeout_s, 1.0)
            while (line := self._read_line(deadline)) is not None:
                if line.startswith("<"):
                    self.last_status = P.parse_status(line)
                    return self.last_status
        except (FrameError, ValueError):
            pass
        return self.last_status

    # ----------------------------------------------------------------- protocol
    def status(self) -> P.Status:
        """Send ``?`` and return the status report."""
        for attempt in range(self.retries + 1):
            self._write(P.STATUS_QUERY)
            deadline = time.monotonic() + self.timeout_s
            while (line := self._read_line(deadline)) is not None:
                if line.startswith("<"):
                    try:
                        self.last_status = P.parse_status(line)
                    except ValueError as exc:
                        raise FrameError(f"garbled status report from the frame: {exc}", self.last_status)
                    return self.last_status
                self._dispatch_unsolicited(line, "?")
            self.log(f"frame: no status report within {self.timeout_s:g} s (try {attempt + 1})")
        raise FrameTimeout(f"the frame at '{self.url}' stopped answering status requests "
                           f"({self.retries + 1} tries of {self.timeout_s:g} s)", self.last_status)

    def send(self, line: str, *, long_running: bool = False) -> list[str]:
        """Send one line and wait for ``ok``; return the informational lines that preceded it.

        A lost response is retried (after checking the device still answers ``?``) if the line is
        idempotent; ``long_running`` lines (homing, barriers) keep waiting while the frame reports motion.
        """
        line = line.strip()
        tries = self.retries + 1 if _IDEMPOTENT.match(line) else 1
        for attempt in range(tries):
            self._write(line.encode() + b"\n")
            result = self._await_ok(line, long_running)
            if result is not None:
                return result
            state = self.status()     # raises FrameTimeout if the device is gone altogether
            if attempt + 1 < tries:
                self.log(f"frame: no response to '{line}' within {self.timeout_s:g} s "
                         f"(state {state.state}); retrying ({attempt + 2}/{tries})")
        raise FrameTimeout(f"no response from the frame to '{line}' after {tries} tries of {self.timeout_s:g} s "
                           f"(the device answers status requests but not commands)", self.last_status)

    def _await_ok(self, line: str, long_running: bool) -> list[str] | None:
        info: list[str] = []
        deadline = time.monotonic() + self.timeout_s
        hard_deadline = time.monotonic() + (self.motion_timeout_s if long_running else 10 * self.timeout_s)
        next_poll = time.monotonic() + 0.25
        while True:
            wait_until = min(deadline, next_poll) if long_running else deadline
            got = self._read_line(wait_until)
            now = time.monotonic()
            if got is None:
                if long_running and now >= next_poll:
                    # While the frame reports motion the answer is legitimately late: keep waiting.
                    self._write(P.STATUS_QUERY)
                    next_poll = now + 0.25
                    continue
                if now >= deadline or now >= hard_deadline:
                    if long_running and now < hard_deadline and self.last_status is not None \
                            and self.last_status.base_state in ("Run", "Home", "Hold"):
                        deadline = now + self.timeout_s
                        continue
                    return None
                continue
            if got.startswith("<"):
                # Our own polls: they extend the wait only while the frame is still moving, so a lost
                # answer to a barrier is still noticed once the frame is Idle.
                try:
                    self.last_status = P.parse_status(got)
                except ValueError:
                    continue
                if long_running and self.last_status.base_state in ("Run", "Home", "Hold"):
                    deadline = now + self.timeout_s
                continue
            deadline = max(deadline, now + self.timeout_s)   # otherwise the timeout measures silence
            if got == "ok":
                return info
            if got.startswith("error:"):
                code = int(got.split(":", 1)[1]) if got[6:].isdigit() else -1
                raise FrameCommandError(code, line, self._try_status())
            if got.startswith("$") or got.startswith("[") and not got.startswith("[MSG"):
                info.append(got)
                continue
            self._dispatch_unsolicited(got, line)
            if got.startswith("[MSG"):
                info.append(got)

    def stream(self, lines) -> None:
        """Send many lines with character counting: keep at most 127 unacknowledged bytes in GRBL's
        128-byte receive buffer, so the planner stays full without overflowing the serial buffer.

        Faster than :meth:`send` for long programs; a lost ``ok`` cannot be retried here (which line it
        belonged to is unknown), so it ends in :class:`FrameTimeout`.
        """
        in_flight: list[tuple[str, int]] = []
        for raw in lines:
            line = raw.strip()
            size = len(line) + 1
            if size > P.RX_BUFFER_BYTES - 1:
                raise InputError(f"G-code line too long for GRBL's {P.RX_BUFFER_BYTES}-byte buffer: '{line[:40]}...'")
            while in_flight and sum(n for _, n in in_flight) + size > P.RX_BUFFER_BYTES - 1:
                self._ack(in_flight.pop(0)[0])
            self._write(line.encode() + b"\n")
            in_flight.append((line, size))
        while in_flight:
            self._ack(in_flight.pop(0)[0])

    def _ack(self, line: str) -> None:
        if self._await_ok(line, long_running=True) is None:
            raise FrameTimeout(f"no response from the frame to streamed line '{line}' within {self.timeout_s:g} s",
                               self.last_status)

    def _read_settings(self) -> dict[int, float]:
        settings = {}
        for item in self.send("$$"):
            m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", item)
            if m:
                settings[int(m.group(1))] = float(m.group(2))
        return settings

    # ----------------------------------------------------------------- motion
    def unlock(self) -> None:
        self.send("$X")

    def home(self) -> P.Status:
        """Run the homing cycle ($H); it also clears an alarm. Returns the Idle status afterwards."""
        if self.settings and not self.settings.get(22, 1):
            self.log("frame: homing is disabled ($22=0); unlocking instead, position is not referenced")
            self.unlock()
        else:
            self.send("$H", long_running=True)
        self.send("G90")
        self.send("G21")
        self.homed = True
        return self.wait_idle()

    def move_to(self, z_m: float) -> None:
        """Queue a rapid move of the laser plane to pedestal-frame height ``z_m`` (checked against travel)."""
        self.geometry.check_levels([z_m], self.travel_m)
        self.send(f"G0 Z{self.geometry.to_machine_mm(z_m):.3f}")

    def wait_idle(self) -> P.Status:
        """Barrier: wait until all queued motion is done and the frame reports Idle."""
        self.send("G4 P0", long_running=True)
        deadline = time.monotonic() + self.motion_timeout_s
        while True:
            status = self.status()
            if status.base_state == "Idle":
                break
            if status.base_state == "Alarm":
                raise FrameAlarm(None, status, "wait for Idle")
            if time.monotonic() > deadline:
                raise FrameTimeout(f"the frame did not become Idle within {self.motion_timeout_s:g} s", status)
            time.sleep(0.02)
        self.position_z_m = self.geometry.to_pedestal_m(status.mpos_mm[2])
        return status

    def laser(self, on: bool) -> None:
        """Switch the laser sheets (spindle output): M3 S<power> / M5, confirmed by a barrier."""
        self.send(f"M3 S{self.laser_power:g}" if on else "M5")
        self.send("G4 P0", long_running=True)
        self.laser_on = bool(on)

    def hold(self) -> None:
        self._write(P.FEED_HOLD)

    def resume(self) -> None:
        self._write(P.CYCLE_START)

    def emergency_stop(self) -> None:
        """Feed hold then soft reset: stops at once; position must be re-homed afterwards."""
        try:
            self._write(P.FEED_HOLD)
            self._write(P.SOFT_RESET)
        finally:
            self.homed = False
            self.laser_on = False
            self.position_z_m = None

    def state_dict(self) -> dict:
        s = self.last_status
        return {"port": self.url, "firmware": self.version,
                "state": s.state if s else None, "mpos_mm": list(s.mpos_mm) if s else None,
                "z_m": self.geometry.to_pedestal_m(s.mpos_mm[2]) if s else None,
                "laser_on": self.laser_on, "homed": self.homed}
