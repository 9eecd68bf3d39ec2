"""The GRBL driver against the emulator on a real pty: motion, state, and every fault path."""

from __future__ import annotations

import time

import pytest

from scanner_io.errors import InputError
from scanner_io.frame import (FrameAlarm, FrameCommandError, FrameDisconnected, FrameGeometry, FrameTimeout,
                              GrblFrame)
from scanner_io.frame import protocol as P
from scanner_io.frame.emulator import Faults, GrblEmulator

GEOM = FrameGeometry(z_home_m=0.05, travel_m=0.13)


@pytest.fixture
def rig():
    """Start an emulator (fast clock, frame near the top) and return a connected-ready driver for it."""
    made = []

    def make(faults=None, settings=None, time_scale=25.0, link=None, **driver_kw):
        emu = GrblEmulator(settings={132: 130.0, **(settings or {})}, faults=faults, time_scale=time_scale,
                           start_z_mm=-10.0, link=link)
        port = emu.start()
        logs = []
        driver_kw.setdefault("timeout_s", 0.5)
        frame = GrblFrame(port, GEOM, log=logs.append, **driver_kw)
        made.append((emu, frame))
        return emu, frame, logs

    yield make
    for emu, frame in made:
        frame.close()
        emu.stop()


def test_protocol_status_roundtrip():
    s = P.Status("Hold:0", (0.0, -1.5, -20.125), 300.0, 1000.0, "S")
    assert P.parse_status(s.format()) == s
    assert P.parse_status("<Idle|MPos:1.000,2.000,3.000|FS:0,0|WCO:0.000,0.000,0.000>").mpos_mm == (1, 2, 3)
    with pytest.raises(ValueError):
        P.parse_status("ok")


def test_geometry_mapping_and_travel():
    g = FrameGeometry(z_home_m=0.05, travel_m=0.13)
    assert g.to_machine_mm(-0.004) == -54.0
    assert g.to_pedestal_m(-54.0) == -0.004
    assert g.quantise(-0.0123456789) == pytest.approx(-0.012346, abs=1e-12)
    g.check_levels([0.05, -0.08])
    with pytest.raises(InputError, match="outside the frame's travel"):
        g.check_levels([-0.081])


def test_connect_home_move_laser(rig):
    emu, frame, logs = rig()
    frame.connect()
    assert frame.version == "1.1h" and frame.settings[132] == 130.0
    assert frame.status().state == "Alarm"                 # homing required at power-up
    st = frame.home()
    assert st.state == "Idle" and st.mpos_mm[2] == -1.0      # default pull-off
    assert frame.position_z_m == pytest.approx(0.049)
    frame.move_to(-0.02)
    assert frame.position_z_m == pytest.approx(0.049)        # not confirmed until Idle
    frame.wait_idle()
    assert frame.position_z_m == -0.02 and emu.mpos()[2] == -70.0
    frame.laser(True)
    assert frame.laser_on and frame.status().laser_on
    frame.laser(False)
    assert not frame.status().laser_on


def test_soft_limits_checked_before_sending(rig):
    emu, frame, logs = rig()
    frame.connect().home()
    sent = len(emu.received)
    with pytest.raises(InputError, match="outside the frame's travel"):
        frame.move_to(-0.2)
    assert len(emu.received) == sent


def test_device_travel_shorter_than_rig(rig):
    emu, frame, logs = rig(settings={132: 60.0})
    frame.connect().home()
    assert frame.travel_m == pytest.approx(0.06)
    with pytest.raises(InputError):
        frame.move_to(-0.02)          # 70 mm below home: beyond the controller's 60 mm


def test_wrong_port_is_bad_input(tmp_path):
    with pytest.raises(InputError, match="cannot open frame port"):
        GrblFrame(str(tmp_path / "no-such-tty")).connect()
    with pytest.raises(InputError, match="cannot open frame port"):
        GrblFrame("bogus://x").connect()


def test_device_without_banner_is_bad_input(rig):
    with pytest.raises(InputError, match="not a GRBL frame"):
        GrblFrame("loop://", banner_timeout_s=0.5).connect()     # echoes, never says Grbl
    emu, frame, logs = rig(faults=Faults(not_grbl=True), banner_timeout_s=0.5)
    with pytest.raises(InputError, match="not a GRBL frame"):
        frame.connect()


def test_lost_response_is_retried(rig):
    emu, frame, logs = rig()
    frame.connect().home()
    n = len(emu.received)
    emu.faults.drop_response_lines = {n + 1}
    frame.send("G21")
    assert any("retrying" in m for m in logs)
    assert emu.received[-2:] == ["G21", "G21"]


def test_lost_responses_then_clear_timeout(rig):
    emu, frame, logs = rig(retries=2)
    frame.connect().home()
    n = len(emu.received)
    emu.faults.drop_response_lines = set(range(n + 1, n + 10))
    t0 = time.monotonic()
    with pytest.raises(FrameTimeout, match=r"no response from the frame to 'G21' after 3 tries"):
        frame.send("G21")
    assert time.monotonic() - t0 < 5
    assert sum(1 for m in logs if "retrying" in m) == 2


def test_silent_device_status_timeout(rig):
    emu, frame, logs = rig(retries=1)
    frame.connect()
    emu.faults.not_grbl = True          # stops answering '?' and lines as GRBL
    with pytest.raises(FrameTimeout, match="stopped answering status"):
        frame.status()


def test_error_response(rig):
    emu, frame, logs = rig()
    frame.connect()
    emu.faults.error_at_line = {len(emu.received) + 1: 33}
    with pytest.raises(FrameCommandError, match=r"error:33 \(the motion command has an invalid target\)"):
        frame.send("G90")


def test_alarm_mid_move_reports_state_and_recovers(rig):
    emu, frame, logs = rig()
    frame.connect().home()
    emu.faults.alarm_at_line = len(emu.received) + 1
    frame.move_to(-0.07)
    with pytest.raises(FrameAlarm) as info:
        frame.wait_idle()
    err = info.value
    assert err.code == 1 and "hard limit" in str(err)
    assert err.state is not None and err.state.state == "Alarm"
    assert -121.0 < err.state.mpos_mm[2] < -1.0
    assert "frame state Alarm" in err.describe_state()
    frame.close()
    frame.connect()               # reset, then homing clears the alarm
    frame.home()
    frame.move_to(-0.01)
    frame.wait_idle()
    assert frame.position_z_m == -0.01


def test_disconnect_is_clear_error(rig):
    emu, frame, logs = rig()
    frame.connect().home()
    emu.disconnect()
    with pytest.raises(FrameDisconnected, match="lost the connection"):
        frame.move_to(-0.01)
        frame.wait_idle()


def test_reconnect_after_disconnect_via_link(rig, tmp_path):
    link = str(tmp_path / "frame")
    emu, frame, logs = rig(faults=Faults(reopen_after_disconnect=True), link=link)
    frame.connect().home()
    emu.disconnect()
    with pytest.raises(FrameDisconnected):
        frame.status()
    frame.reconnect()
    frame.home()
    assert frame.status().state == "Idle"


def test_slow_device_within_timeout(rig):
    emu, frame, logs = rig(faults=Faults(latency_s=0.15), timeout_s=1.0)
    frame.connect().home()
    frame.move_to(-0.01)
    frame.wait_idle()
    assert frame.position_z_m == -0.01
    assert not any("retrying" in m for m in logs)


def test_emergency_stop_loses_position(rig):
    emu, frame, logs = rig(time_scale=2.0)
    frame.connect().home()
    frame.move_to(-0.05)
    time.sleep(0.2)
    frame.emergency_stop()
    assert frame.position_z_m is None and not frame.homed
    time.sleep(0.2)
    assert emu.state() == "Alarm"


def test_character_counting_stream_never_overflows(rig):
    """A naive burst overflows GRBL's 128-byte receive buffer; character counting never does."""
    program = [f"G1 Z-{1 + (i % 5)}.000 F3000" for i in range(40)]
    emu, frame, logs = rig(time_scale=5.0)
    frame.connect().home()
    frame.stream(program)
    frame.wait_idle()
    assert emu.rx_overflows == 0
    assert emu.received[-41:-1] == program                       # every line arrived whole, in order
    assert frame.position_z_m == pytest.approx(GEOM.to_pedestal_m(-5.0))
    # The same burst written at once loses bytes, which is what the counting prevents.
    frame._write("".join(line + "\n" for line in program).encode())
    time.sleep(0.3)
    assert emu.rx_overflows > 0


def test_report_settings_corrected_on_connect(rig):
    emu, frame, logs = rig(settings={10: 0, 13: 1})
    frame.connect()
    assert emu.settings[10] == 1 and emu.settings[13] == 0
    assert any("$13=0" in m for m in logs)


def test_lost_answer_to_a_barrier_is_noticed_and_retried(rig):
    """While the frame is Idle, status polls must not keep a lost 'ok' to G4 P0 waiting forever."""
    emu, frame, logs = rig()
    frame.connect().home()
    n = len(emu.received)
    emu.faults.drop_response_lines = {n + 2}          # n+1: the move, n+2: its G4 P0 barrier
    t0 = time.monotonic()
    frame.move_to(-0.03)
    frame.wait_idle()
    assert time.monotonic() - t0 < 4 * frame.timeout_s + 1
    assert frame.position_z_m == -0.03
    assert any("no response to 'G4 P0'" in m for m in logs)


def test_socket_url_through_a_tcp_bridge(rig):
    """serial_for_url's socket:// (a frame behind a serial-to-network adapter): a TCP bridge to the pty."""
    import socket
    import threading

    import serial as pyserial

    emu, _, _ = rig()
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    stop = threading.Event()

    def bridge():
        conn, _ = server.accept()
        conn.settimeout(0.02)
        tty = pyserial.serial_for_url(emu.port, timeout=0.02)
        while not stop.is_set():
            try:
                data = conn.recv(4096)
                if not data:
                    break
                tty.write(data)
            except socket.timeout:
                pass
            out = tty.read(tty.in_waiting or 1)
            if out:
                conn.sendall(out)
        conn.close()
        tty.close()

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    frame = GrblFrame(f"socket://127.0.0.1:{port}", GEOM, timeout_s=1.0)
    try:
        frame.connect().home()
        frame.move_to(-0.01)
        frame.wait_idle()
        assert frame.version == "1.1h" and frame.position_z_m == -0.01
    finally:
        frame.close()
        stop.set()
        thread.join(timeout=5)
        server.close()
