"""The GRBL emulator, spoken to directly over its pty with pyserial (no driver in between)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import serial

from scanner_io.frame import protocol as P
from scanner_io.frame.emulator import Faults, GrblEmulator


class Raw:
    """A bare serial client: write lines, read lines with a deadline."""

    def __init__(self, port):
        self.ser = serial.serial_for_url(port, baudrate=115200, timeout=0.05)
        self.buf = b""

    def send(self, data: bytes):
        self.ser.write(data)

    def line(self, timeout=2.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if b"\n" in self.buf:
                raw, self.buf = self.buf.split(b"\n", 1)
                text = raw.decode().strip()
                if text:
                    return text
                continue
            self.buf += self.ser.read(256)
        return None

    def until(self, pred, timeout=3.0):
        seen = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = self.line(max(0.01, end - time.monotonic()))
            if got is None:
                break
            seen.append(got)
            if pred(got):
                return seen
        raise AssertionError(f"no matching line; saw {seen}")

    def ask(self, line: str):
        self.send(line.encode() + b"\n")
        return self.until(lambda s: s == "ok" or s.startswith("error:") or s.startswith("ALARM:"))

    def status(self):
        self.send(b"?")
        return P.parse_status(self.until(lambda s: s.startswith("<"))[-1])


@pytest.fixture
def emu():
    made = []

    def make(**kw):
        kw.setdefault("time_scale", 20.0)
        kw.setdefault("start_z_mm", -5.0)      # near the home switch: homing stays short
        e = GrblEmulator(**kw)
        port = e.start()
        made.append(e)
        return e, Raw(port)

    yield make
    for e in made:
        e.stop()


def test_banner_on_reset_and_alarm_until_homed(emu):
    e, c = emu()
    c.send(P.SOFT_RESET)
    lines = c.until(lambda s: s.startswith("[MSG"))
    assert any(P.BANNER_RE.match(s) for s in lines)
    assert "[MSG:'$H'|'$X' to unlock]" in lines
    assert c.status().state == "Alarm"
    assert c.ask("G0 Z-10")[-1] == "error:9"          # G-code locked out in alarm
    assert c.ask("$X") == ["[MSG:Caution: Unlocked]", "ok"]
    assert c.status().state == "Idle"


def test_status_report_is_realtime_and_not_answered_ok(emu):
    e, c = emu(settings={22: 0})
    c.send(b"?")
    first = c.line()
    assert first.startswith("<Idle|MPos:") and "|FS:" in first
    assert c.line(timeout=0.3) is None                   # no 'ok' follows a real-time command


def test_ok_before_motion_done_and_g4_p0_is_a_barrier(emu):
    e, c = emu(time_scale=10.0)
    c.ask("$H")
    t0 = time.monotonic()
    assert c.ask("G0 Z-51") == ["ok"]
    t_ok = time.monotonic() - t0
    assert c.status().state == "Run"                      # accepted, still moving
    assert c.ask("G4 P0") == ["ok"]
    t_done = time.monotonic() - t0
    st = c.status()
    assert st.state == "Idle" and st.mpos_mm[2] == pytest.approx(-51.0, abs=1e-3)
    # 50 mm at $112 = 600 mm/min (10 mm/s) with $122 = 50 mm/s^2: trapezoid d/v + v/a = 5.2 s simulated.
    expected = (50.0 / 10.0 + 10.0 / 50.0) / 10.0
    assert t_ok < 0.2
    assert t_done == pytest.approx(expected, rel=0.25)


def test_gcode_errors(emu):
    e, c = emu(settings={22: 0})
    assert c.ask("G1 Z-5")[-1] == "error:22"             # no feed rate yet
    assert c.ask("G99")[-1] == "error:20"
    assert c.ask("Z")[-1] in ("error:1", "error:2")
    assert c.ask("$Q")[-1] == "error:3"
    assert c.ask("$H")[-1] == "error:5"                  # homing disabled
    assert c.ask("G1 Z-1 F300") == ["ok"]
    assert c.ask("M3 S500") == ["ok"]
    assert c.status().laser_on and c.status().spindle == 500
    assert c.ask("M5") == ["ok"] and not c.status().laser_on


def test_soft_limit_alarm_needs_reset(emu):
    e, c = emu(settings={132: 100.0})
    c.ask("$H")
    c.send(b"G0 Z-150\n")
    lines = c.until(lambda s: s == P.RESET_TO_CONTINUE)
    assert "ALARM:2" in lines
    c.send(b"G0 Z-10\n")
    assert c.line(timeout=0.3) is None                  # ignored until reset
    c.send(P.SOFT_RESET)
    c.until(lambda s: P.BANNER_RE.match(s) is not None)
    assert c.status().state == "Alarm"


def test_feed_hold_and_resume(emu):
    e, c = emu(time_scale=5.0, start_z_mm=-5.0)
    c.ask("$H")
    c.ask("G0 Z-40")
    time.sleep(0.1)
    c.send(P.FEED_HOLD)
    time.sleep(0.15)
    held = c.status()
    assert held.state == "Hold:0"
    time.sleep(0.2)
    assert c.status().mpos_mm == held.mpos_mm             # not moving while held
    c.send(P.CYCLE_START)
    c.ask("G4 P0")
    assert c.status().mpos_mm[2] == pytest.approx(-40.0)


def test_reset_while_moving_is_alarm_3(emu):
    e, c = emu(time_scale=4.0, start_z_mm=-3.0)
    c.ask("$H")
    c.ask("G0 Z-50")
    time.sleep(0.1)
    c.send(P.SOFT_RESET)
    lines = c.until(lambda s: P.BANNER_RE.match(s) is not None)
    assert "ALARM:3" in lines


def test_faults_drop_error_alarm_disconnect(emu):
    e, c = emu(faults=Faults(drop_response_lines={2}, error_at_line={3: 33}, alarm_at_line=5, alarm_code=1))
    assert c.ask("$X") == ["[MSG:Caution: Unlocked]", "ok"]          # line 1
    c.send(b"G21\n")                                                  # line 2: response lost
    assert c.line(timeout=0.4) is None
    assert c.ask("G90")[-1] == "error:33"                             # line 3
    assert c.ask("G0 Z-1") == ["ok"]                                  # line 4
    c.send(b"G0 Z-60\n")                                              # line 5: alarm mid-move
    lines = c.until(lambda s: s.startswith("ALARM:"))
    assert lines[-1] == "ALARM:1"
    z = c.status().mpos_mm[2]
    assert -60.0 < z < -1.0                                          # stopped part way
    e.disconnect()
    with pytest.raises(serial.SerialException):
        for _ in range(20):
            c.send(b"?")
            c.ser.read(10)
            time.sleep(0.02)


def test_alarm_mid_move_fires_when_one_tick_covers_the_move(emu):
    """On a loaded machine one motion tick can span a whole (time-scaled) move: the alarm armed for it must
    trip all the same, halfway, not be skipped because the move ended within the tick."""
    e, c = emu(faults=Faults(alarm_at_line=3, alarm_code=1), time_scale=1e5)   # a 59 mm move in < 1 tick
    assert c.ask("$X")[-1] == "ok"                                    # line 1
    assert c.ask("G0 Z-1") == ["ok"]                                  # line 2
    c.send(b"G0 Z-60\n")                                              # line 3: alarm mid-move
    assert c.until(lambda s: s.startswith("ALARM:"))[-1] == "ALARM:1"
    assert c.status().mpos_mm[2] == pytest.approx(-30.5, abs=0.5)     # stopped where the alarm tripped


def test_alarm_at_time_and_latency(emu):
    e, c = emu(settings={22: 0}, faults=Faults(alarm_at_time_s=0.3, alarm_code=9, latency_s=0.2))
    t0 = time.monotonic()
    c.send(b"G21\n")
    assert c.line() == "ok"
    assert time.monotonic() - t0 >= 0.2
    assert c.until(lambda s: s.startswith("ALARM:"))[-1] == "ALARM:9"


def test_not_grbl_device_has_no_banner(emu):
    e, c = emu(faults=Faults(not_grbl=True))
    c.send(P.SOFT_RESET)
    c.send(b"G0 Z1\n")
    lines = []
    while (got := c.line(timeout=0.3)) is not None:
        lines.append(got)
    assert lines and not any(P.BANNER_RE.match(s) for s in lines)


def test_emulate_frame_command_prints_port(tmp_path):
    link = tmp_path / "frame"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "emulate-frame", "--link", str(link),
                             "--time-scale", "50"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port == str(link) and link.is_symlink()
        c = Raw(port)
        c.send(P.SOFT_RESET)
        assert any(P.BANNER_RE.match(s) for s in c.until(lambda s: s.startswith("[MSG")))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0
    assert not link.exists()


def test_hold_from_idle_keeps_queued_motion_waiting(emu):
    e, c = emu(settings={22: 0})
    c.send(P.FEED_HOLD)
    time.sleep(0.05)
    assert c.status().state == "Hold:0"
    assert c.ask("G0 Z-5") == ["ok"]                    # accepted into the planner, but not started
    time.sleep(0.2)
    assert c.status().mpos_mm[2] == 0.0
    c.send(P.CYCLE_START)
    assert c.ask("G4 P0") == ["ok"]
    assert c.status().mpos_mm[2] == -5.0
