"""``workbench scan`` end to end, against ``workbench emulate-frame`` on a real pty (both real processes)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from scanner_io import scanfolder as sf
from conftest import REPO, run_cli

# The frame and folder tests scan the rig's fixed levels (their G-code line counts depend on it); the
# default hem plan (a pre-pass first) has its own tests below.
SMALL = ["--levels", "3", "--level-plan", "rig", "--scale", "0.1", "--quiet"]
HEM_SMALL = ["--levels", "3", "--scale", "0.1", "--quiet"]
# Driver lines per session: $$, $H, G90, G21, G4 P0, then 8 per level (G0, G4 P0, M5, G4 P0, M3, G4 P0, M5,
# G4 P0): line 14 is the move to the second level.
SECOND_LEVEL_MOVE = 14


# One copy of the rig description for the whole module, so that scans compared with each other share it.
RIG_COPY: list[Path] = []
HEM_RIG: list[Path] = []     # the same rig with its top level near the demo drape's hem: a short pre-pass


@pytest.fixture(scope="module", autouse=True)
def rig_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "rig.json"
    rig = json.loads((REPO / "assets" / "rig_virtual.json").read_text())
    rig.setdefault("checkerboard", {})["views"] = 3      # fewer lens-calibration views: a smaller test
    path.write_text(json.dumps(rig))
    RIG_COPY[:] = [path]
    hem = path.with_name("rig_hem.json")
    rig["frame"]["levels_z_m"] = [-0.036, -0.05]
    hem.write_text(json.dumps(rig))
    HEM_RIG[:] = [hem]
    yield path
    RIG_COPY.clear()
    HEM_RIG.clear()


class Emulator:
    def __init__(self, tmp: Path, *flags: str, time_scale: float = 50.0):
        self.port = str(tmp / f"frame{len(list(tmp.glob('frame*')))}")
        self.proc = subprocess.Popen([sys.executable, "-m", "workbench", "emulate-frame", "--link", self.port,
                                      "--time-scale", str(time_scale), "--rig-file", str(RIG_COPY[0]), *flags],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == self.port

    def stop(self):
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture
def emulator(tmp_path):
    made = []

    def make(*flags, **kw):
        emu = Emulator(tmp_path, *flags, **kw)
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()


def scan(out, *args, cat=None):
    cat = cat or Path(out).parent / "catalogue.sqlite"
    rig = [] if "--resume" in args else ["--rig-file", str(RIG_COPY[0])]
    return run_cli("scan", "--out", str(out), "--catalogue", str(cat), *rig, *args, timeout=300)


def images_of(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for fmt in sf.FRAME_FORMATS
            for p in sorted((Path(folder) / sf.IMAGES).glob(f"*.{fmt}"))}


def one_error_line(proc_or_stderr) -> str:
    stderr = proc_or_stderr if isinstance(proc_or_stderr, str) else proc_or_stderr.stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert "Traceback" not in stderr
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, stderr
    return errors[0]


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """A small virtual scan, captured but not processed; tests that change it work on a copy."""
    out = tmp_path_factory.mktemp("cli") / "virtual"
    proc = scan(out, *SMALL, "--no-process", "--json", "-")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["status"] == "captured" and len(result["levels"]) == 3
    return out


@pytest.mark.slow
def test_serial_scan_sections_equal_virtual_scan(tmp_path, emulator):
    virtual = tmp_path / "v"
    proc = scan(virtual, *SMALL, "--json", str(tmp_path / "v.json"))
    assert proc.returncode == 0, proc.stderr
    emu = emulator()
    serial = tmp_path / "s"
    proc = scan(serial, *SMALL, "--rig", "serial", "--port", emu.port, "--camera", "virtual",
                "--json", str(tmp_path / "s.json"))
    assert proc.returncode == 0, proc.stderr
    a, b = np.load(virtual / sf.SECTIONS_NPZ), np.load(serial / sf.SECTIONS_NPZ)
    assert sorted(a.files) == sorted(b.files) and "a" in a.files
    for key in a.files:      # NaN marks lost coverage; it must be lost in the same places
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key
    mv = json.loads((tmp_path / "v.json").read_text())["metrics"]["captures"][0]
    ms = json.loads((tmp_path / "s.json").read_text())["metrics"]["captures"][0]
    assert mv["dc_percent"] == ms["dc_percent"] and mv["nodes"] == ms["nodes"]
    record = sf.read_scan_json(serial)
    assert record["status"] == "processed"
    from workbench.catalogue import Catalogue

    with Catalogue(tmp_path / "catalogue.sqlite") as cat:        # both scans, with their metrics
        row = cat.get(record["id"])
        assert row["status"] == "processed" and row["levels_captured"] == 3
        assert row["metrics"]["captures"][0]["dc_percent"] == ms["dc_percent"]
        assert len(cat.scans()) == 2


def scan_in_process(out, *args) -> tuple[int, str]:
    """``workbench scan`` through the CLI's own ``main()`` in this process: the same checks and the same error
    line as a subprocess, without a new interpreter's imports (the subprocess path is every other test's)."""
    from workbench.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = main(["scan", "--out", str(out), "--catalogue", str(Path(out).parent / "catalogue.sqlite"),
                         "--rig-file", str(RIG_COPY[0]), *args])
        except SystemExit as exc:  # argparse's own usage errors
            code = exc.code
    return code, err.getvalue()


# The first two cases run in a real subprocess (the contract as other tools see it), the rest through main().
@pytest.mark.parametrize("args, message", [
    (["--rig", "serial", "--port", "/dev/no-such-tty", "--camera", "virtual"], "cannot open frame port"),
    (["--level-plan", "densest"], "invalid choice"),
    (["--rig", "serial", "--port", "loop://", "--camera", "virtual"], "not a GRBL frame"),
    (["--levels-z=-0.01,-0.5"], "outside the frame's travel"),
    (["--levels", "3", "--levels-z=-0.01"], "not both"),
    (["--camera", "webcam"], "unknown camera spec 'webcam'"),
    (["--rig", "serial", "--camera", "virtual"], "needs --port"),
    (["--levels", "0", "--level-plan", "rig"], "at least 1"),
    (["--level-plan", "hem", "--levels", "1"], "the hem plan needs at least 2 levels"),
    (["--level-plan", "hem", "--levels-z=-0.01,-0.02"], "not both"),
    (["--scale", "2"], "--scale must be in (0, 1]"),
])
def test_bad_input_exit_2(tmp_path, args, message, request):
    args = ["--scale", "0.1", "--quiet", "--no-process", *args]
    if request.node.callspec.indices["args"] < 2:
        proc = scan(tmp_path / "bad", *args)
        code, stderr = proc.returncode, proc.stderr
    else:
        code, stderr = scan_in_process(tmp_path / "bad", *args)
    assert code == 2, stderr
    assert message in one_error_line(stderr)
    assert not (tmp_path / "bad" / sf.SCAN_JSON).exists()


def test_short_controller_travel_exit_2(tmp_path, emulator):
    emu = emulator("--travel-mm", "60")      # the controller's $132 is shorter than the rig's levels need
    proc = scan(tmp_path / "b", *SMALL, "--no-process", "--rig", "serial", "--port", emu.port, "--camera", "virtual")
    assert proc.returncode == 2 and "outside the frame's travel" in one_error_line(proc)
    assert not (tmp_path / "b").exists()            # bad input leaves nothing behind


def test_lost_response_retried(tmp_path, emulator, baseline):
    emu = emulator("--drop-response", str(SECOND_LEVEL_MOVE))
    out = tmp_path / "retry"
    proc = scan(out, *SMALL, "--no-process", "--rig", "serial", "--port", emu.port, "--camera", "virtual",
                "--timeout", "0.5")
    assert proc.returncode == 0, proc.stderr
    assert "retrying (2/3)" in proc.stderr
    assert images_of(out) == images_of(baseline)


def test_lost_responses_then_timeout_exit_3(tmp_path, emulator):
    lines = ",".join(str(SECOND_LEVEL_MOVE + i) for i in range(3))
    emu = emulator("--drop-response", lines)
    out = tmp_path / "timeout"
    proc = scan(out, *SMALL, "--no-process", "--rig", "serial", "--port", emu.port, "--camera", "virtual",
                "--timeout", "0.5")
    assert proc.returncode == 3, proc.stderr
    line = one_error_line(proc)
    assert "no response from the frame to 'G0 Z" in line and "after 3 tries" in line and "1/3 levels kept" in line
    record = sf.read_scan_json(out)
    assert record["status"] == "interrupted" and record["last_error"]["type"] == "FrameTimeout"


def test_alarm_mid_scan_then_resume(tmp_path, emulator, baseline):
    emu = emulator("--alarm-at-line", str(SECOND_LEVEL_MOVE))
    out = tmp_path / "alarm"
    common = [*SMALL, "--no-process", "--rig", "serial", "--port", emu.port, "--camera", "virtual"]
    proc = scan(out, *common, "--json", str(tmp_path / "alarm.json"))
    assert proc.returncode == 3, proc.stderr
    line = one_error_line(proc)
    assert "ALARM:1" in line and "hard limit" in line and "frame state Alarm" in line
    assert "1/3 levels kept" in line and "--resume" in line
    result = json.loads((tmp_path / "alarm.json").read_text())
    assert result["frame_state"]["state"] == "Alarm" and result["levels_captured"] == 1
    record = sf.read_scan_json(out)
    assert [lv["status"] for lv in record["levels"]] == ["captured", "pending", "pending"]
    proc = scan(out, "--rig", "serial", "--port", emu.port, "--camera", "virtual", "--resume", "--no-process",
                "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert sf.read_scan_json(out)["status"] == "captured"
    assert images_of(out) == images_of(baseline)


def test_disconnect_is_clear_error(tmp_path, emulator):
    emu = emulator("--disconnect-at-line", str(SECOND_LEVEL_MOVE))
    out = tmp_path / "unplugged"
    proc = scan(out, *SMALL, "--no-process", "--rig", "serial", "--port", emu.port, "--camera", "virtual")
    assert proc.returncode == 3, proc.stderr
    assert "lost the connection to the frame" in one_error_line(proc)
    assert [lv["status"] for lv in sf.read_scan_json(out)["levels"]] == ["captured", "pending", "pending"]


@pytest.mark.slow
def test_sigkill_mid_scan_then_resume_is_identical(tmp_path, emulator, baseline):
    emu = emulator(time_scale=4.0)          # slow enough to be killed between levels
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "workbench", "scan", "--out", str(out), "--catalogue",
           str(tmp_path / "c.sqlite"), "--rig-file", str(RIG_COPY[0]), *SMALL, "--no-process", "--rig", "serial", "--port", emu.port,
           "--camera", "virtual"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            try:
                levels = sf.read_scan_json(out)["levels"]
            except Exception:
                levels = []
            if any(lv["status"] == "captured" for lv in levels):
                break
            time.sleep(0.02)
        else:
            pytest.fail("the scan never captured a level")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    record = sf.read_scan_json(out)        # still a whole, valid file
    assert record["status"] == "scanning" and sf.pending_levels(record)
    resumed = run_cli("scan", "--out", str(out), "--catalogue", str(tmp_path / "c.sqlite"), "--rig", "serial",
                      "--port", emu.port, "--camera", "virtual", "--resume", "--no-process", "--quiet",
                      "--json", "-", timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout)["status"] == "captured"
    assert images_of(out) == images_of(baseline)
    assert not list(out.rglob(".*.tmp"))


def test_existing_scan_needs_resume(baseline, tmp_path):
    proc = scan(baseline, *SMALL, "--no-process", cat=tmp_path / "c.sqlite")
    assert proc.returncode == 2 and "--resume" in one_error_line(proc)
    proc = scan(tmp_path / "none", "--resume", "--no-process", "--quiet")
    assert proc.returncode == 2 and "nothing to resume" in one_error_line(proc)


@pytest.mark.parametrize("damage, message", [
    ("corrupt", "is corrupt or not an image file"),
    ("wrong_size", "but the rig's camera takes 600x400"),
    ("no_element", "no calibration element found"),
])
def test_bad_frames_in_a_captured_folder_exit_2(baseline, tmp_path, damage, message):
    """Processing a captured folder whose frames are damaged: one clear error line, exit 2."""
    import shutil

    import cv2

    out = tmp_path / "s"
    shutil.copytree(baseline, out)
    if damage == "no_element":
        target = sf.find_frame(sf.calibration_image(out, 1))
        cv2.imwrite(str(target), np.full((400, 600), 12, np.uint8))
    else:
        target = sf.find_frame(sf.level_image(out, 1, 2, True))
        if damage == "corrupt":
            target.write_bytes(target.read_bytes()[:200])
        else:
            cv2.imwrite(str(target), np.zeros((100, 150), np.uint8))
    proc = scan(out, "--resume", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert message in one_error_line(proc)


def test_default_scan_runs_the_prepass_and_processes_with_the_plans_bins(tmp_path):
    """``workbench scan`` without a plan: pre-pass, levels to the hem, PGM frames, 2880 curtain bins."""
    out = tmp_path / "hem"
    proc = run_cli("scan", "--out", str(out), "--catalogue", str(tmp_path / "c.sqlite"), "--rig-file",
                   str(HEM_RIG[0]), *HEM_SMALL, "--json", "-", timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    record = sf.read_scan_json(out)
    pre = record["prepass"]
    assert record["level_plan"] == "hem" and record["frame_format"] == "pgm" and pre["hem_low_z_m"] < -0.05
    z = [lv["z_m"] for lv in record["levels"]]
    assert len(z) == 3 and z[0] == -0.036 and z[-1] == pytest.approx(pre["hem_low_z_m"], abs=1e-6)
    assert all(c > 0 for c in pre["coverage"][:-2]) and pre["coverage"][-2:] == [0.0, 0.0]
    names = set(images_of(out))
    assert len(names) == 3 * 8 + 4 + 4 * 3 and all(n.endswith(".pgm") for n in names)
    assert result["status"] == "processed" and result["metrics"]["scan"]["curtain_bins"] == 2880
    assert result["metrics"]["captures"][0]["nodes"] > 0


def test_resume_keeps_the_stored_plan(baseline, tmp_path):
    proc = scan(baseline, "--resume", "--level-plan", "hem", "--no-process", "--quiet")
    assert proc.returncode == 2 and "leave out --level-plan" in one_error_line(proc)


def test_playback_cameras_cannot_take_the_prepass(baseline, tmp_path, emulator):
    emu = emulator()
    proc = scan(tmp_path / "replay", *HEM_SMALL, "--no-process", "--rig", "serial", "--port", emu.port,
                "--camera", f"folder:{baseline}")
    assert proc.returncode == 2 and "--level-plan rig" in one_error_line(proc)
    assert not (tmp_path / "replay").exists()


def test_one_level_is_the_top_level_without_a_prepass(tmp_path):
    """``--levels 1`` (the GUI's Capture) keeps working under the default plan: the top level, no pre-pass."""
    out = tmp_path / "one"
    proc = scan(out, "--levels", "1", "--scale", "0.1", "--quiet", "--no-process")
    assert proc.returncode == 0, proc.stderr
    record = sf.read_scan_json(out)
    assert record["level_plan"] == "rig" and record["prepass"] is None
    assert [lv["z_m"] for lv in record["levels"]] == [-0.003]
