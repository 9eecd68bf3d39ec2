"""The scan runner on the virtual rig and on the emulated frame (pty), without the command line."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from scanner_io import scanfolder as sf
from scanner_io.cameras import open_cameras
from scanner_io.errors import InputError
from scanner_io.frame import FrameAlarm, FrameGeometry, GrblFrame, VirtualFrame
from scanner_io.frame.emulator import Faults, GrblEmulator
from scanner_io.meshio import load_mesh
from scanner_io.render import VirtualRig
from scanner_io.rig import load_rig
from workbench.catalogue import Catalogue
from workbench.runner import ScanLock, ScanRunner, plan_levels

REPO = Path(__file__).resolve().parents[1]
LEVELS = [-0.004, -0.02, -0.036]
PREVIEW_PX = 120      # pre-pass preview frames (the hem plan): 120 x 80 px finds the demo drape's hem bottom
HEM_TOP = [-0.036, -0.05]  # the hem plan's tests start the pre-pass near the hem: fewer steps


@pytest.fixture(scope="module")
def setup():
    rig = load_rig().scaled(0.08).with_levels(LEVELS)
    rig.checkerboard["views"] = 2          # keep the test small; the pipeline is not run here
    mesh = load_mesh(REPO / "assets" / "demo_drape.ply")
    return rig, mesh


def make_runner(out, setup, frame=None, catalogue=None, **kw):
    """A runner on the small rig; the rig's fixed levels unless ``level_plan`` says otherwise (most tests
    here are about the frame and the folder, not the plan)."""
    rig, mesh = setup
    frame = frame or VirtualFrame(FrameGeometry.from_rig(rig))
    vr = VirtualRig(rig, mesh, seed=0)
    cams = open_cameras("virtual", rig, frame=frame, virtual_rig=vr)
    kw.setdefault("level_plan", "rig")
    kw.setdefault("preview_width_px", PREVIEW_PX)
    return ScanRunner(out, rig=rig, frame=frame, cameras=cams, process=False, catalogue=catalogue, **kw)


def images_of(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for fmt in sf.FRAME_FORMATS
            for p in sorted((folder / sf.IMAGES).glob(f"*.{fmt}"))}


@pytest.fixture(scope="module")
def baseline(setup, tmp_path_factory):
    out = tmp_path_factory.mktemp("baseline") / "scan"
    events = []
    make_runner(out, setup, progress=events.append).run()
    return out, events


@pytest.fixture
def emulator():
    made = []

    def make(**faults):
        emu = GrblEmulator(settings={132: 130.0}, faults=Faults(**faults), time_scale=50.0, start_z_mm=-20.0)
        emu.start()
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()


def test_plan_levels(setup):
    rig, _ = setup
    assert plan_levels(rig) == LEVELS
    assert plan_levels(rig, n=2) == [-0.004, -0.036]
    with pytest.raises(InputError):
        plan_levels(rig, n=0)


def test_virtual_scan_completes(baseline, setup):
    out, events = baseline
    rig, _ = setup
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_CAPTURED
    assert [lv["status"] for lv in record["levels"]] == ["captured"] * 3
    assert [lv["z_confirmed_m"] for lv in record["levels"]] == LEVELS
    assert [c["serial"] for c in record["cameras"]] == [c.serial for c in rig.cameras]
    names = set(images_of(out))
    for k in range(3):
        for c in range(4):
            assert {f"L{k:02d}_cam{c}_laser-on.pgm", f"L{k:02d}_cam{c}_laser-off.pgm"} <= names
    assert {f"calib_cam{c}.pgm" for c in range(4)} <= names and record["checkerboard_views"] == 2
    assert not any(n.endswith(".png") for n in names) and record["frame_format"] == "pgm"
    assert record["level_plan"] == "rig" and record["curtain_bins"] == 720 and record["prepass"] is None
    on = sf.read_pgm(sf.level_image(out, 1, 0, True, "pgm"))
    off = sf.read_pgm(sf.level_image(out, 1, 0, False, "pgm"))
    assert on.shape == (rig.cameras[0].resolution[1], rig.cameras[0].resolution[0])
    assert on.astype(int).sum() > off.astype(int).sum() + 1000     # the laser stripe is in the on frame
    done = [e["done"] for e in events]
    assert done == sorted(done) and done[-1] == 3 and events[-1]["stage"] == "done"
    assert {"plan", "calibration", "home", "level", "done"} <= {e["stage"] for e in events}


def test_serial_scan_equals_virtual(baseline, setup, emulator, tmp_path):
    rig, _ = setup
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    out = tmp_path / "serial"
    make_runner(out, setup, frame=frame, frame_kind="serial").run()
    assert images_of(out) == images_of(baseline[0])
    assert any(line.startswith("$H") for line in emu.received)
    assert sf.read_scan_json(out)["frame"]["firmware"] == "1.1h"


def test_alarm_mid_scan_keeps_levels_and_resume_completes(baseline, setup, emulator, tmp_path):
    rig, _ = setup
    # Arm the alarm on the line that starts the second level's move (a limit switch trips mid-move).
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    out = tmp_path / "alarm"
    cat = Catalogue(tmp_path / "cat.sqlite")
    runner = make_runner(out, setup, frame=frame, catalogue=cat, frame_kind="serial")
    original = runner._capture_level

    def capture(level):
        if level["index"] == 1:
            emu.faults.alarm_at_line = len(emu.received) + 1   # the next line is this level's move
        original(level)

    runner._capture_level = capture
    with pytest.raises(FrameAlarm) as info:
        runner.run()
    assert info.value.code == 1
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_INTERRUPTED
    assert [lv["status"] for lv in record["levels"]] == ["captured", "pending", "pending"]
    err = record["last_error"]
    assert err["level"] == 1 and err["frame_state"]["state"] == "Alarm" and "ALARM:1" in err["message"]
    assert cat.get(record["id"])["levels_captured"] == 1
    # Resume on the same (still alarmed) frame: reset, re-home, capture the rest.
    frame2 = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    make_runner(out, setup, frame=frame2, catalogue=cat, resume=True, frame_kind="serial").run()
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_CAPTURED and record["last_error"] is None
    assert images_of(out) == images_of(baseline[0])
    row = cat.get(record["id"])
    assert row["levels_captured"] == 3 and [lv["status"] for lv in row["levels"]] == ["captured"] * 3


def test_levels_out_of_travel_rejected_before_motion(setup, emulator, tmp_path):
    rig, _ = setup
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig))
    runner = make_runner(tmp_path / "x", setup, frame=frame, levels_z=[-0.02, -0.2])
    with pytest.raises(InputError, match="outside the frame's travel"):
        runner.run()
    assert emu.received == []


def test_lock_and_folder_rules(baseline, setup, tmp_path):
    out = tmp_path / "locked"
    with ScanLock(out / ".scan.lock", f"scan folder {out}"):
        with pytest.raises(InputError, match="another scan is already running"):
            make_runner(out, setup).run()
    with pytest.raises(InputError, match="already holds a scan"):
        make_runner(baseline[0], setup).run()
    with pytest.raises(InputError, match="nothing to resume"):
        make_runner(tmp_path / "empty", setup, resume=True).run()
    with pytest.raises(InputError, match="same seed"):
        make_runner(baseline[0], setup, resume=True, seed=5).run()


def test_reader_never_sees_half_written_files(setup, tmp_path):
    out = tmp_path / "watched"
    stop = threading.Event()
    seen = {"json": 0, "frames": 0, "bad": []}

    def watch():
        while not stop.is_set():
            try:
                text = (out / sf.SCAN_JSON).read_text()
            except FileNotFoundError:
                text = None
            if text is not None:
                try:
                    json.loads(text)
                    seen["json"] += 1
                except ValueError as exc:
                    seen["bad"].append(f"scan.json: {exc}")
            for img in list((out / sf.IMAGES).glob("*.p[gn][mg]")) if (out / sf.IMAGES).is_dir() else []:
                data = np.frombuffer(img.read_bytes(), np.uint8)   # PGM and PNG both decode here
                if cv2.imdecode(data, cv2.IMREAD_UNCHANGED) is None:
                    seen["bad"].append(img.name)
                seen["frames"] += 1

    thread = threading.Thread(target=watch)
    thread.start()
    try:
        make_runner(out, setup).run()
    finally:
        stop.set()
        thread.join()
    assert seen["bad"] == []
    assert seen["json"] > 3 and seen["frames"] > 10


def test_a_connected_frame_stays_connected(setup, emulator, tmp_path):
    """The GUI connects the frame itself; a scan must not close it (nor open the port twice)."""
    rig, _ = setup
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0).connect()
    make_runner(tmp_path / "gui", setup, frame=frame, frame_kind="serial").run()
    assert frame.connected
    frame.move_to(0.0)
    frame.wait_idle()
    assert frame.position_z_m == 0.0
    frame.close()


def test_folder_playback_rescan_is_identical(baseline, setup, tmp_path):
    """Playback cameras (folder:DIR) behind the frame reproduce a stored scan exactly."""
    rig, _ = setup
    frame = VirtualFrame(FrameGeometry.from_rig(rig))
    cams = open_cameras(f"folder:{baseline[0]}", rig, frame=frame)
    out = tmp_path / "replay"
    ScanRunner(out, rig=rig, frame=frame, cameras=cams, process=False, level_plan="rig").run()
    assert images_of(out) == images_of(baseline[0])
    # playback cannot take a pre-pass: the hem plan says so before anything is stored
    with pytest.raises(InputError, match="pre-pass"):
        ScanRunner(tmp_path / "replay-hem", rig=rig, frame=frame, cameras=cams, process=False, level_plan="hem").run()
    assert not (tmp_path / "replay-hem").exists()


def test_one_scan_per_frame(setup, emulator, tmp_path):
    from workbench.runner import frame_lock_path

    rig, _ = setup
    emu = emulator()
    lock_path = frame_lock_path(emu.port, tmp_path)
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    with ScanLock(lock_path, f"frame {emu.port}"):
        runner = make_runner(tmp_path / "second", setup, frame=frame,
                             extra_locks=[ScanLock(lock_path, f"frame {emu.port}")])
        with pytest.raises(InputError, match=f"another scan is already running on frame {emu.port}"):
            runner.run()
    assert emu.received == []                       # refused before touching the frame


def test_resume_of_a_complete_scan_needs_no_frame(baseline, setup, emulator, tmp_path):
    import shutil

    rig, _ = setup
    out = tmp_path / "copy"
    shutil.copytree(baseline[0], out)
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    result = make_runner(out, setup, frame=frame, resume=True).run()
    assert result["status"] == sf.SCAN_CAPTURED
    assert emu.received == []


def test_emergency_stop_from_another_thread(baseline, setup, emulator, tmp_path):
    """The GUI's Stop button: emergency_stop() while the runner waits on the frame ends the scan with
    ALARM:3, keeps the finished levels, and the scan resumes to the same images."""
    rig, _ = setup
    emu = emulator()
    emu.time_scale = 5.0                                 # slow moves, so the stop lands mid-move
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    out = tmp_path / "estop"
    errors = []
    stopped = threading.Event()

    def stop_when_moving():
        deadline = time.monotonic() + 20
        while emu.state() != "Run" and time.monotonic() < deadline:
            time.sleep(0.002)
        frame.emergency_stop()
        stopped.set()

    def progress(event):
        if event["stage"] == "level" and event["level"] == 1 and "moving" in event["message"]:
            threading.Thread(target=stop_when_moving).start()

    def run():
        try:
            make_runner(out, setup, frame=frame, progress=progress, frame_kind="serial").run()
        except Exception as exc:  # noqa: BLE001 - handed to the test thread
            errors.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(timeout=60)
    assert stopped.is_set() and errors and isinstance(errors[0], FrameAlarm) and errors[0].code == 3
    assert [lv["status"] for lv in sf.read_scan_json(out)["levels"]] == ["captured", "pending", "pending"]
    emu.time_scale = 50.0
    frame2 = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    make_runner(out, setup, frame=frame2, resume=True, frame_kind="serial").run()
    assert images_of(out) == images_of(baseline[0])


# ------------------------------------------------------------------------------------ the hem plan
@pytest.fixture(scope="module")
def hem_setup(setup):
    rig, mesh = setup
    return rig.with_levels(HEM_TOP), mesh


@pytest.fixture(scope="module")
def hem_baseline(hem_setup, tmp_path_factory):
    out = tmp_path_factory.mktemp("hem") / "scan"
    events = []
    make_runner(out, hem_setup, level_plan="hem", hem_levels=4, progress=events.append).run()
    return out, events


def test_hem_plan_runs_the_prepass_then_scans_to_the_hem(hem_baseline, hem_setup):
    """The default plan: the runner's pre-pass (frame moves, preview frames, coverage) is the library's
    ``virtual_prepass`` exactly, and the levels run evenly from the top level to the hem bottom it found."""
    from scanner_io import levelplan as lp

    out, events = hem_baseline
    rig, mesh = hem_setup
    record = sf.read_scan_json(out)
    assert record["level_plan"] == "hem" and record["curtain_bins"] == 2880 and record["frame_format"] == "pgm"
    pre = lp.virtual_prepass(mesh, rig, width_px=PREVIEW_PX)
    stored = record["prepass"]
    np.testing.assert_allclose(stored["heights_z_m"], pre.heights_z)
    np.testing.assert_allclose(stored["coverage"], pre.coverage)
    assert stored["preview_px"] == [PREVIEW_PX, 80] and stored["hem_low_z_m"] == pytest.approx(pre.hem_low_z)
    z_min = float(mesh.vertices[:, 2].min())
    assert z_min <= pre.hem_low_z <= z_min + 2 * lp.PREPASS_STEP_M
    planned = [lv["z_m"] for lv in record["levels"]]
    np.testing.assert_allclose(planned, lp.levels_to_hem(rig.levels_z, pre, 4), atol=1e-6)
    assert [lv["status"] for lv in record["levels"]] == ["captured"] * 4
    np.testing.assert_allclose([lv["z_confirmed_m"] for lv in record["levels"]], planned, atol=1e-6)
    names = set(images_of(out))
    assert {f"L{k:02d}_cam{c}_laser-{s}.pgm" for k in range(4) for c in range(4) for s in ("on", "off")} <= names
    stages = [e["stage"] for e in events]
    assert stages.index("home") < stages.index("prepass") < stages.index("level")
    assert sum(s == "prepass" for s in stages) == len(pre.heights_z)


def test_hem_plan_fault_then_resume_uses_the_stored_plan(hem_baseline, hem_setup, emulator, tmp_path):
    """An ALARM on the second level's move after the pre-pass keeps the plan and the finished level; the
    resumed scan moves only to the stored pending levels (no second pre-pass) and ends with the same
    frames as an uninterrupted scan."""
    rig, _ = hem_setup
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    out = tmp_path / "hem-alarm"
    runner = make_runner(out, hem_setup, frame=frame, frame_kind="serial", level_plan="hem", hem_levels=4)
    original = runner._capture_level

    def capture(level):
        if level["index"] == 1:
            # the alarm trips halfway through the move even when one emulator tick spans the whole move
            # (a loaded machine at 50x): test_emulator's test_alarm_mid_move_fires_when_one_tick_covers_the_move
            emu.faults.alarm_at_line = len(emu.received) + 1
        original(level)

    runner._capture_level = capture
    with pytest.raises(FrameAlarm):
        runner.run()
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_INTERRUPTED and record["prepass"] is not None
    assert [lv["status"] for lv in record["levels"]] == ["captured", "pending", "pending", "pending"]
    planned = [lv["z_m"] for lv in record["levels"]]
    assert planned == [lv["z_m"] for lv in sf.read_scan_json(hem_baseline[0])["levels"]]
    before = len(emu.received)
    frame2 = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    # the resumed runner is asked for the rig plan: the stored hem plan wins all the same
    make_runner(out, hem_setup, frame=frame2, resume=True, frame_kind="serial", level_plan="rig").run()
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_CAPTURED and [lv["z_m"] for lv in record["levels"]] == planned
    moves = [ln for ln in emu.received[before:] if ln.startswith("G0")]
    assert len(moves) == 3                 # the three pending levels, nothing of a pre-pass
    assert images_of(out) == images_of(hem_baseline[0])


def test_hem_plan_fault_during_prepass_resumes_with_a_new_prepass(hem_baseline, hem_setup, emulator, tmp_path):
    """Stopped during the pre-pass, a scan has no levels yet: it is kept as interrupted, and its resume runs
    the pre-pass again and ends with the same levels and frames."""
    rig, _ = hem_setup
    emu = emulator()
    frame = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    out = tmp_path / "hem-prepass-alarm"

    def progress(event):
        if event["stage"] == "prepass" and "-40.0 mm" in event["message"]:
            emu.faults.alarm_at_line = len(emu.received) + 1      # this height's move, halfway

    runner = make_runner(out, hem_setup, frame=frame, frame_kind="serial", level_plan="hem", hem_levels=4,
                         progress=progress)
    with pytest.raises(FrameAlarm):
        runner.run()
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_INTERRUPTED and record["levels"] == [] and record["prepass"] is None
    frame2 = GrblFrame(emu.port, FrameGeometry.from_rig(rig), timeout_s=1.0)
    make_runner(out, hem_setup, frame=frame2, resume=True, frame_kind="serial").run()
    record = sf.read_scan_json(out)
    assert record["status"] == sf.SCAN_CAPTURED
    assert record["levels"] and [lv["z_m"] for lv in record["levels"]] == \
        [lv["z_m"] for lv in sf.read_scan_json(hem_baseline[0])["levels"]]
    assert images_of(out) == images_of(hem_baseline[0])


def test_unknown_plan_or_too_few_hem_levels_is_an_input_error(setup, tmp_path):
    with pytest.raises(InputError, match="unknown level plan"):
        make_runner(tmp_path / "a", setup, level_plan="densest")
    with pytest.raises(InputError, match="at least 2 levels"):
        make_runner(tmp_path / "b", setup, level_plan="hem", hem_levels=1)
