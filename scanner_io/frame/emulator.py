"""A GRBL 1.1 device emulator on a real pseudo-terminal, with fault injection.

The emulator opens a pty (``os.openpty``), keeps the slave side open itself (so that clients may come
and go without the master seeing EIO) and speaks GRBL 1.1 on the master side:

- the banner ``Grbl 1.1h ['$' for help]`` at start and after every soft reset (Ctrl-X);
- every received line is answered ``ok`` or ``error:N`` once it has been parsed and queued; motion goes
  into a 15-block planner queue, so ``ok`` does not mean the move is done. ``G4`` dwells and ``M3``/``M5``
  wait for the queue to drain first, which makes ``G4 P0`` a motion barrier (as in GRBL);
- real-time bytes ``?`` (status report), ``!`` (feed hold), ``~`` (resume) and Ctrl-X (reset);
- ``$$`` settings, ``$I``, ``$G``, ``$X`` unlock, ``$H`` homing, ``$N=V`` setting writes;
- moves follow a trapezoidal velocity profile with the ``$11x`` max rates and ``$12x`` accelerations;
  soft limits (``$20``) raise ``ALARM:2``, leaving the physical travel raises ``ALARM:1`` (hard limit);
- with homing enabled (``$22=1``) the device starts in Alarm until it is homed or unlocked.

Command semantics live in ``emulator_gcode.py`` and motion in ``emulator_motion.py`` (mixins sharing this
class's state and lock).

``time_scale`` runs the simulated clock faster than the wall clock, so tests can use realistic settings
without waiting for them. Faults (see :class:`Faults`): drop the response to given lines, ``error:N`` at a
line, an ``ALARM`` at a line (mid-move) or at a time, a disconnect at a line or a time, and latency.
"""

from __future__ import annotations

import os
import queue
import re
import select
import sys
import threading
import time
import tty
from dataclasses import dataclass, field

from scanner_io.frame import protocol as P
from scanner_io.frame.emulator_gcode import GcodeMixin
from scanner_io.frame.emulator_motion import MotionMixin, _Block

DEFAULT_SETTINGS = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 1, 21: 0, 22: 1, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 250.0, 101: 250.0, 102: 800.0,
    110: 500.0, 111: 500.0, 112: 600.0,     # max rate, mm/min: a lead-screw Z frame is slow
    120: 10.0, 121: 10.0, 122: 50.0,        # acceleration, mm/s^2
    130: 1.0, 131: 1.0, 132: 300.0,         # max travel, mm (X and Y are not used by the drape frame)
}


@dataclass
class Faults:
    """Faults to inject. Line numbers count every received line from 1 (real-time bytes do not count)."""

    drop_response_lines: set[int] = field(default_factory=set)
    error_at_line: dict[int, int] = field(default_factory=dict)   # line -> error code
    alarm_at_line: int | None = None     # ALARM during (halfway through) the move that line starts
    alarm_at_time_s: float | None = None  # seconds after start()
    alarm_code: int = 1
    disconnect_at_line: int | None = None
    disconnect_at_time_s: float | None = None
    reopen_after_disconnect: bool = False  # open a fresh pty (and move the link) after a disconnect
    latency_s: float = 0.0                # added before every response and status report
    not_grbl: bool = False                # answer like some other firmware (no GRBL banner)


class GrblEmulator(GcodeMixin, MotionMixin):
    """Emulated GRBL 1.1 frame. ``start()`` returns the pty path to connect to; ``stop()`` ends it."""

    TICK_S = 0.005

    def __init__(self, settings: dict | None = None, faults: Faults | None = None, time_scale: float = 1.0,
                 link: str | None = None, start_z_mm: float | None = None, log=None):
        if time_scale <= 0:
            raise ValueError("time_scale must be positive")
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings.update(settings or {})
        self.faults = faults or Faults()
        self.time_scale = float(time_scale)
        self.link = link
        self.log = log
        # Physical position below the home switch (mm, <= 0); GRBL's MPos = physical - offset.
        z0 = -0.5 * float(self.settings[132]) if start_z_mm is None else float(start_z_mm)
        self._phys = [-0.5 * float(self.settings[130]), -0.5 * float(self.settings[131]), z0]
        self._offset = list(self._phys)        # at power-up GRBL calls wherever it is 0
        self._lock = threading.RLock()
        self._idle = threading.Condition(self._lock)
        self._blocks: list[_Block] = []
        self._v = 0.0
        self._hold = False
        self._state = "Idle"
        self._critical = False
        self._homed = False
        self._homing = False
        self._spindle_on = False
        self._spindle_s = 0.0
        self._feed = 0.0
        self._modal = {"motion": 0, "absolute": True, "feed": None, "s": 0.0}
        self._lines: queue.Queue = queue.Queue()
        self._rx_lock = threading.Lock()
        self._rx_used = 0
        self.rx_overflows = 0
        self._line_buf = bytearray()
        self._line_no = 0
        self._alarm_armed_line: int | None = None  # the line whose queued move carries the armed alarm
        self._write_lock = threading.Lock()
        self._master = self._slave = None
        self._port = None
        self._running = False
        self._t0 = 0.0
        self._threads: list[threading.Thread] = []
        self._time_fault_done = {"alarm": False, "disconnect": False}
        self.disconnected = threading.Event()
        self.received: list[str] = []           # every line, for tests and logs
        if self.settings[22]:
            self._state = "Alarm"

    # ----------------------------------------------------------------- life cycle
    @property
    def port(self) -> str:
        return self.link or self._port

    def start(self) -> str:
        self._open_pty()
        self._running = True
        self._t0 = time.monotonic()
        for target in (self._reader, self._executor, self._motion):
            thread = threading.Thread(target=target, daemon=True, name=f"grbl-emu-{target.__name__}")
            thread.start()
            self._threads.append(thread)
        self._send_banner()
        return self.port

    def stop(self) -> None:
        self._running = False
        self._lines.put(None)
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2)
        self._close_pty()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)      # no echo, no CR/LF translation: the pty behaves like a serial cable
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._port = os.ttyname(slave)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self._port, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        with self._write_lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self._master = self._slave = None

    def disconnect(self) -> None:
        """Close the pty as an unplugged USB cable would; reopen a fresh one if the faults say so."""
        self._say_log("disconnect")
        self._close_pty()
        self.disconnected.set()
        with self._lock:
            self._blocks.clear()
            self._v = 0.0
            self._idle.notify_all()
        if self.faults.reopen_after_disconnect and self._running:
            self._open_pty()
            self.disconnected.clear()
            self._send_banner()
            if self.log:
                self.log(f"reopened on {self._port}")

    # ----------------------------------------------------------------- output
    def _say_log(self, text: str) -> None:
        if self.log:
            self.log(text)

    def _write(self, text: str, delay: bool = True) -> None:
        if delay and self.faults.latency_s:
            time.sleep(self.faults.latency_s)
        data = (text + "\r\n").encode()
        with self._write_lock:
            if self._master is None:
                return
            end = time.monotonic() + 0.5
            while data and time.monotonic() < end:
                try:
                    n = os.write(self._master, data)
                    data = data[n:]
                except BlockingIOError:
                    select.select([], [self._master], [], 0.05)   # nobody is reading: wait, then drop
                except OSError:
                    return

    def _send_banner(self) -> None:
        if self.faults.not_grbl:
            self._write("start\r\necho: Marlin 2.1.2", delay=False)
            return
        self._write("\r\n" + P.BANNER, delay=False)
        if self._state == "Alarm":
            self._write(P.UNLOCK_HINT, delay=False)

    # ----------------------------------------------------------------- simulated clock
    def _sleep_sim(self, seconds: float) -> None:
        end = time.monotonic() + seconds / self.time_scale
        while self._running and time.monotonic() < end:
            time.sleep(min(0.01, max(0.0, end - time.monotonic())))

    # ----------------------------------------------------------------- status
    def mpos(self) -> tuple[float, float, float]:
        with self._lock:
            return tuple(round(p - o, 3) for p, o in zip(self._phys, self._offset))

    def state(self) -> str:
        with self._lock:
            return self._state

    def status_line(self) -> str:
        with self._lock:
            acc = "S" if self._spindle_on else ""
            return P.Status(self._state, self.mpos(), self._v * 60.0 if self._blocks else 0.0,
                            self._spindle_s if self._spindle_on else 0.0, acc).format()

    # ----------------------------------------------------------------- reader: real-time bytes and lines
    def _reader(self) -> None:
        while self._running:
            master = self._master
            if master is None:
                time.sleep(0.02)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.02)
                data = os.read(master, 1024) if ready else b""
            except (OSError, ValueError):
                time.sleep(0.02)
                continue
            for byte in data:
                self._on_byte(byte)
            self._check_time_faults()

    def _check_time_faults(self) -> None:
        t = time.monotonic() - self._t0
        f = self.faults
        if f.alarm_at_time_s is not None and not self._time_fault_done["alarm"] and t >= f.alarm_at_time_s:
            self._time_fault_done["alarm"] = True
            self.inject_alarm(f.alarm_code)
        if (f.disconnect_at_time_s is not None and not self._time_fault_done["disconnect"]
                and t >= f.disconnect_at_time_s):
            self._time_fault_done["disconnect"] = True
            self.disconnect()

    def _on_byte(self, byte: int) -> None:
        if byte == P.STATUS_QUERY[0]:
            if not self.faults.not_grbl:
                self._write(self.status_line())
        elif byte == P.FEED_HOLD[0]:
            with self._lock:
                if self._state in ("Run", "Idle"):      # GRBL holds from Idle too (Hold:0 at once)
                    self._hold = True
                    self._state = "Hold:1" if self._blocks else "Hold:0"
        elif byte == P.CYCLE_START[0]:
            with self._lock:
                if self._hold:
                    self._hold = False
                    self._state = "Run" if self._blocks else "Idle"
        elif byte == P.SOFT_RESET[0]:
            self.soft_reset()
        else:
            # The 128-byte serial receive buffer: bytes wait there until the protocol loop reads their
            # line. GRBL's serial interrupt drops what does not fit, which is why senders count characters.
            with self._rx_lock:
                if self._rx_used >= P.RX_BUFFER_BYTES:
                    self.rx_overflows += 1
                    return
                self._rx_used += 1
            if byte in (0x0A, 0x0D):
                # Both end a line; an empty line is answered 'ok' too (so "\r\n" gets two answers, as in GRBL).
                line = self._line_buf.decode(errors="replace")
                self._line_buf.clear()
                self._lines.put(line)
            else:
                self._line_buf.append(byte)

    def soft_reset(self) -> None:
        """Ctrl-X: stop at once. Position is lost if the frame was moving (ALARM:3)."""
        with self._lock:
            moving = bool(self._blocks) or self._homing
            self._blocks.clear()
            self._v = 0.0
            self._hold = False
            self._homing = False
            self._spindle_on = False
            self._modal.update(motion=0, absolute=True)
            while not self._lines.empty():
                try:
                    self._lines.get_nowait()
                except queue.Empty:
                    break
            self._line_buf.clear()
            with self._rx_lock:
                self._rx_used = 0
            if moving:
                self._homed = False
                self._state = "Alarm"
            elif self._critical or (self.settings[22] and not self._homed):
                self._state = "Alarm"
            elif self._state != "Alarm":
                self._state = "Idle"
            self._critical = False
            self._idle.notify_all()
        if moving:
            self._write("ALARM:3", delay=False)
        self._send_banner()

    def inject_alarm(self, code: int) -> None:
        """Raise ``ALARM:code`` now, as a limit switch or the controller would."""
        with self._lock:
            self._blocks.clear()
            self._v = 0.0
            self._hold = False
            self._homing = False
            self._spindle_on = False
            self._state = "Alarm"
            self._critical = code in P.CRITICAL_ALARMS
            if code in (1, 3, 6, 8, 9):
                self._homed = False
            self._idle.notify_all()
        self._say_log(f"ALARM:{code}")
        self._write(f"ALARM:{code}", delay=False)
        if self._critical:
            self._write(P.RESET_TO_CONTINUE, delay=False)

    # ----------------------------------------------------------------- executor: one line at a time
    def _executor(self) -> None:
        while self._running:
            line = self._lines.get()
            if line is None:
                return
            with self._rx_lock:
                self._rx_used = max(0, self._rx_used - len(line) - 1)
            try:
                self._execute(line)
            except Exception as exc:  # the emulator must never die silently on a malformed line
                self._say_log(f"emulator error on {line!r}: {exc}")
                self._write("error:20")

    def _execute(self, raw: str) -> None:
        self._line_no += 1
        n = self._line_no
        self.received.append(raw)
        f = self.faults
        if f.disconnect_at_line == n:
            self.disconnect()
            return
        if self._critical:
            return     # GRBL ignores input until it is reset
        if f.not_grbl:
            self._write("echo:Unknown command: \"" + raw.strip() + "\"")
            return
        if n in f.error_at_line:
            self._respond(n, f"error:{f.error_at_line[n]}")
            return
        response = self._process(raw, n)
        if response is not None:
            self._respond(n, response)
        if f.alarm_at_line == n and self._alarm_armed_line != n:  # a line without a move: the alarm at once
            self.inject_alarm(f.alarm_code)

    def _respond(self, n: int, text: str) -> None:
        if n in self.faults.drop_response_lines:
            self._say_log(f"dropped response {text!r} to line {n}")
            return
        self._write(text)

    def _process(self, raw: str, n: int) -> str | None:
        line = re.sub(r"\([^)]*\)|;.*$", "", raw).replace(" ", "").replace("\t", "").upper()
        if not line:
            return "ok"
        if line.startswith("$"):
            return self._system(line)
        if self.state() == "Alarm":
            return "error:9"
        return self._gcode(line, n)










def main_loop(emulator: GrblEmulator, out=sys.stdout) -> None:
    """Run until interrupted, printing the port path first (what ``workbench emulate-frame`` does)."""
    port = emulator.start()
    out.write(port + "\n")
    out.flush()
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()
