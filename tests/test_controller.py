"""The GUI-free controller: job runner (progress, Stop, one job at a time), rig state machine, data-folder
security, real inputs, calibration against the virtual rig's ground truth, exports, and the serve CLI's
input errors. No browser involved.
"""

from __future__ import annotations

import io
import json
import threading
import time

import numpy as np
import pytest
import trimesh

from workbench.controller import Busy, Cancelled, Controller, JobRunner

OBJ = "obj/Fabric_1_Sample_1_Capture_1.obj"


class Recorder:
    """Collects every event a controller publishes (what a connected client would receive)."""

    def __init__(self, controller):
        self.events: list[tuple[str, object]] = []
        controller.subscribe(lambda e, p: self.events.append((e, p)))

    def of(self, name):
        return [p for e, p in self.events if e == name]

    def notes(self, level=None):
        return [n for n in self.of("notify") if level is None or n["level"] == level]


# A smaller search for the Fit and Discover buttons (same code path, the commands' own options): one star
# round with one seed per candidate and a one-seed verification; discovery on 8 captures, one seed each.
FIT_ARGS = ("--rounds", "1", "--seeds-per-candidate", "1", "--final-seeds", "1")
DISCOVER_ARGS = ("--max-captures", "8", "--seeds", "1")


@pytest.fixture
def ctl(shared_data, tmp_path):
    c = Controller(data_dirs=[shared_data / "cusick_bdp"], work_dir=tmp_path, rig_options={"scale": 0.1},
                   fit_args=FIT_ARGS, discover_args=DISCOVER_ARGS)
    yield c
    if c.jobs.running:
        c.stop()
        c.wait(30)


# ------------------------------------------------------------------------------------------ job runner
def test_job_runner_progress_stop_and_busy():
    events = []
    finished = []
    runner = JobRunner(lambda e, p: events.append((e, dict(p))), finished.append)
    started = threading.Event()

    def long_job(ctx):
        started.set()
        for i in range(1000):
            ctx.progress(i / 1000, f"step {i}")
            time.sleep(0.005)
        return "finished"

    runner.start("Long", long_job)
    assert started.wait(5)
    with pytest.raises(Busy):
        runner.start("Other", lambda ctx: None)
    time.sleep(0.05)
    assert runner.stop()
    job = runner.wait(10)
    assert job.status == "cancelled" and job.progress < 0.5
    assert finished == [job]
    progress = [p["progress"] for e, p in events if e == "job" and p["status"] == "running"]
    assert len(progress) > 2 and progress == sorted(progress)
    assert not runner.running and not runner.stop()


def test_job_failure_is_reported_not_raised():
    runner = JobRunner(lambda e, p: None, lambda job: None)
    runner.start("Broken", lambda ctx: 1 / 0)
    job = runner.wait(5)
    assert job.status == "failed" and "ZeroDivisionError" in job.error
    runner.start("Next", lambda ctx: "ok")  # the runner survives
    assert runner.wait(5).result == "ok"


def test_cancelled_raised_by_check():
    stop = threading.Event()
    from workbench.controller import Job, JobContext

    ctx = JobContext(Job("x"), stop, lambda e, p: None)
    ctx.check()
    stop.set()
    with pytest.raises(Cancelled):
        ctx.progress(0.5)


def _burst(q, n):
    """Worker target: a live view far faster than its consumer, interleaved with progress lines."""
    for k in range(n):
        q.put(("cloth", k))
        if k % 10 == 0:
            q.put(("line", f"line {k}"))
    return "finished"


def test_worker_passes_every_line_but_only_the_newest_live_update():
    from workbench.app.worker import run_in_worker
    from workbench.controller import Job, JobContext

    got = []

    def slow_consumer(kind, payload):
        got.append((kind, payload))
        time.sleep(0.3)  # meanwhile the whole burst is queued

    ctx = JobContext(Job("x"), threading.Event(), lambda e, p: None)
    assert run_in_worker(_burst, (50,), ctx, slow_consumer, latest_only=("cloth",)) == "finished"
    cloths = [p for k, p in got if k == "cloth"]
    assert [p for k, p in got if k == "line"] == [f"line {k}" for k in range(0, 50, 10)]  # all, in order
    assert cloths[-1] == 49 and cloths == sorted(cloths)  # the newest always arrives; order kept
    assert len(cloths) <= 5  # stale ones were skipped, not queued up behind the slow consumer


def test_live_cloth_streams_one_cloth_until_it_settles_and_can_stop_the_solve():
    from sim.builder import build_drape_model
    from sim.mesh import grid_mesh
    from sim.params import ClothParams
    from sim.solver import SolveCancelled, solve
    from workbench.app.simulation import LiveCloth

    # two bending lengths whose drapes settle at different checks (with the solver's defaults)
    stiff, soft = ClothParams.from_bending_length(0.04), ClothParams.from_bending_length(0.008)
    model, init = build_drape_model([stiff, soft], [0, 1], spacing=0.01)
    reference = solve(model, init, max_steps=20000, check_every=200)
    shown = int(np.argmin(reference.steps))  # the cloth that settles first; the other runs on
    assert reference.converged.all() and reference.steps[shown] < reference.steps[1 - shown]
    sent = []
    live = LiveCloth(sent.append, every_s=0.0, cloth=shown)
    res = solve(model, init, max_steps=20000, check_every=200, callback=live)
    assert [m["step"] for m in sent] == list(range(200, int(reference.steps[shown]) + 1, 200))  # not after
    v, f = grid_mesh(model.grid, res.positions[shown], 0.5 * stiff.sample_diameter)
    assert np.array_equal(sent[-1]["vertices"], v) and np.array_equal(sent[-1]["faces"], f)  # its final state
    with pytest.raises(SolveCancelled):  # Stop: the callback's False ends the solve at that check
        solve(model, init, max_steps=20000, check_every=200, callback=LiveCloth(sent.append, stop=lambda: True))


# ------------------------------------------------------------------------------------------ data
def test_only_files_in_the_data_folders_open(ctl, shared_data):
    rec = Recorder(ctl)
    files = ctl.list_files()
    assert f"cusick_bdp/{OBJ}" in files and "cusick_bdp/fabric_01.npz" in files
    assert all(p.resolve().is_relative_to((shared_data / "cusick_bdp").resolve()) for p in files.values())
    for bad in ("/etc/passwd", "cusick_bdp/../../../etc/passwd", "../README.md", str(shared_data / "README.md")):
        assert ctl.open_file(bad) is None
    errors = rec.notes("error")
    assert len(errors) == 4 and all("not a file in the data folders" in n["body"] for n in errors)
    assert not ctl.jobs.running


def test_open_real_drape_shows_sections_surface_and_metrics(ctl):
    rec = Recorder(ctl)
    ctl.open_file(f"cusick_bdp/{OBJ}")
    job = ctl.wait(120)
    assert job.status == "done", job.error
    measured = rec.of("measured")[0]
    levels = measured["levels"]
    assert len(levels) >= 3
    for level in levels:
        pts = level["points"]
        assert len(pts) > 50 and np.allclose(pts[:, 2], level["z_m"])
        r = np.hypot(pts[:, 0], pts[:, 1])
        assert 0.085 < np.median(r) < 0.155  # between the pedestal and the sample radius
        assert level["a"][0] / 2 == pytest.approx(np.mean(r), rel=0.05)  # a0/2 is the mean radius
    dc = measured["metrics"]["captures"][0]["dc_percent"]
    assert 15 < dc < 80  # the range of the real data set (shared/data/README.md)
    surface = rec.of("surface")[0]["mesh"]
    assert surface.vertices[:, 2].min() < levels[-1]["z_m"] + 1e-3
    state = rec.of("state")[-1]
    assert state["loaded"] == f"cusick_bdp/{OBJ}" and state["has"]["surface"] and not state["busy"]


def test_opening_says_what_the_input_did_not(tmp_path):
    """An input without a density is measured with DESIGN's default, and the browser says so (as
    `workbench measure` does); with meta.json stating the density, nothing is said."""
    import shutil
    from pathlib import Path

    for folder, meta in (("bare", None), ("stated", {"areal_density_kg_m2": 0.15})):
        data = tmp_path / folder
        data.mkdir()
        shutil.copy(Path(__file__).resolve().parents[1] / "assets" / "demo_drape.ply", data / "drape.ply")
        if meta is not None:
            (data / "meta.json").write_text(json.dumps(meta))
        ctl = Controller(data_dirs=[data], work_dir=tmp_path / f"work-{folder}")
        rec = Recorder(ctl)
        assert ctl.open_file(f"{folder}/drape.ply") is not None
        assert ctl.wait(120).status == "done"
        said = [n["body"] for n in rec.notes("warning")]
        if meta is None:
            assert len(said) == 1 and "areal_density_kg_m2 0.2 is assumed" in said[0]
        else:
            assert said == []


def test_exports(ctl):
    with pytest.raises(Exception, match="nothing to report"):
        ctl.export("report")
    ctl.open_file(f"cusick_bdp/{OBJ}")
    assert ctl.wait(120).status == "done"
    name, data = ctl.export("params")
    assert name.endswith("-params.json") and json.loads(data)["params"]["bending_length_m"] > 0
    name, data = ctl.export("surface")
    mesh = trimesh.load(io.BytesIO(data), file_type="ply")
    assert len(mesh.faces) > 100
    report = json.loads(ctl.export("report")[1])
    assert report["measure"]["captures"][0]["dc_percent"] > 0
    with pytest.raises(Exception, match="unknown export"):
        ctl.export("passwords")


# ------------------------------------------------------------------------------------------ rig
def test_rig_state_machine(ctl):
    rec = Recorder(ctl)
    ctl.go_to_level(1)
    assert ctl.wait(30).status == "failed"
    assert "press Home first" in rec.notes("error")[-1]["body"]
    ctl.home()
    assert ctl.wait(30).status == "done" and ctl.rig_status.status == "ready"
    levels = ctl.rig_status.levels_z_m
    ctl.go_to_level(2)
    ctl.wait(30)
    assert ctl.rig_status.z_m == pytest.approx(levels[2], abs=1e-6) and ctl.rig_status.level == 2
    ctl.jog(+1, 0.004)
    ctl.wait(30)
    assert ctl.rig_status.z_m == pytest.approx(levels[2] + 0.004, abs=1e-6)
    ctl.jog(-1, 0.004)
    ctl.wait(30)
    assert ctl.rig_status.z_m == pytest.approx(levels[2], abs=1e-6)
    ctl.go_to_level(len(levels))
    assert ctl.wait(30).status == "failed" and "does not exist" in rec.notes("error")[-1]["body"]
    ctl.laser(True)
    ctl.wait(30)
    assert ctl.rig_status.laser_on
    ctl.laser(False)
    ctl.wait(30)
    assert not ctl.rig_status.laser_on


def test_capture_shows_four_frames_with_the_stripe(ctl):
    rec = Recorder(ctl)
    ctl.open_file(f"cusick_bdp/{OBJ}")
    ctl.wait(120)
    for action in (ctl.home, lambda: ctl.go_to_level(1), lambda: ctl.laser(True), ctl.capture):
        action()
        assert ctl.wait(60).status == "done", ctl.jobs.last.error
    frames = rec.of("frames")[-1]
    assert len(frames["images"]) == 4
    found = [s for s in frames["stripes"] if s is not None and len(s) > 20]
    assert len(found) >= 2  # the laser line is seen by at least two cameras
    for stripe, image in zip(frames["stripes"], frames["images"]):
        if stripe is not None and len(stripe):
            u, v = np.round(stripe).astype(int).T
            ok = (u >= 0) & (v >= 0) & (u < image.shape[1]) & (v < image.shape[0])
            # detected stripe pixels are brighter than the frame's median: the laser is there
            assert np.median(image[v[ok], u[ok]]) > np.median(image) + 10


def test_calibration_finds_the_element_corners(ctl):
    rec = Recorder(ctl)
    ctl.calibrate()
    job = ctl.wait(120)
    assert job.status == "done", job.error
    cal = rec.of("calibration")[0]
    assert len(cal["cameras"]) == 4 and cal["error_px"] < 2.0
    vr = ctl._rig.virtual_rig()
    for k, cam in enumerate(cal["cameras"]):
        truth = vr.element_corners_px(k)  # the renderer's own ground truth, not the calibration code
        dist = np.linalg.norm(np.asarray(cam["corners"])[:, None, :] - truth[None, :, :], axis=2).min(axis=1)
        assert dist.max() < 3.0, f"camera {k}: corners off by {dist.max():.1f} px"
        assert len(cam["lines"]) == 4


# ------------------------------------------------------------------------------------------ pipeline
def test_fit_and_discover_need_a_measurement_first(ctl):
    rec = Recorder(ctl)
    assert ctl.fit() is None and ctl.discover() is None
    assert [n["title"] for n in rec.notes("warning")] == ["Fit", "Discover"]


def test_missing_capabilities_say_so_and_bugs_are_not_disguised(tmp_path, monkeypatch):
    """A part not built yet is a clear 'not built yet'; a part that exists but is broken is not."""
    from workbench.app.adapters import Unavailable, need

    with pytest.raises(Unavailable, match="Teleport is not built yet .needs sim.teleport."):
        need("sim.teleport", what="Teleport")
    with pytest.raises(Unavailable, match=r"needs scanner_io.fourier.no_such_function"):
        need("scanner_io.fourier", "no_such_function", what="Something")
    (tmp_path / "broken_part.py").write_text("import a_module_that_does_not_exist\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError):  # a bug inside an existing module must surface as a bug
        need("broken_part", what="Broken part")


def test_slider_changes_replace_a_running_simulation(ctl, monkeypatch):
    """A newer slider value stops the running simulation and starts one with the new value.

    The simulator is replaced by a slow loop here: this tests the controller's scheduling, not physics.
    """
    from workbench.app import adapters

    runs = []

    def slow_sim(params, ctx, seed=0):
        runs.append(dict(params))
        for _ in range(200):
            ctx.progress(0.5, "settling")
            time.sleep(0.01)
        v = np.zeros((3, 3))
        return {"vertices": v, "faces": np.array([[0, 1, 2]]), "metrics": {"dc_percent": 50.0, "nodes": 6},
                "params": params}

    monkeypatch.setattr(adapters, "simulate", slow_sim)
    ctl.simulate({"bending_length_m": 0.02})
    time.sleep(0.1)
    ctl.simulate({"bending_length_m": 0.05})
    ctl.simulate({"bending_length_m": 0.06})  # only the newest pending value runs
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (len(runs) < 2 or ctl.jobs.running):
        time.sleep(0.05)
    assert [r["bending_length_m"] for r in runs] == [0.02, 0.06]
    assert ctl.session.sim["params"]["bending_length_m"] == 0.06


def test_every_subscriber_gets_the_same_events(ctl):
    a, b = Recorder(ctl), Recorder(ctl)
    ctl.home()
    ctl.wait(30)
    assert a.events and [e for e, _ in a.events] == [e for e, _ in b.events]


# ------------------------------------------------------------------------------------------ serve CLI
@pytest.mark.parametrize("argv,message", [
    (["serve", "--data", "/no/such/folder"], "data folder /no/such/folder does not exist"),
    (["serve", "--rig", "serial"], "--frame-port"),
    (["serve", "--port", "70000"], "not a TCP port"),
])
def test_serve_input_errors(cli, argv, message):
    result = cli(*argv, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], result.stderr


@pytest.mark.slow
def test_fit_streams_the_settling_candidates_and_stop_ends_it_at_once(ctl):
    import multiprocessing

    rec = Recorder(ctl)
    ctl.open_file(f"cusick_bdp/{OBJ}")
    assert ctl.wait(120).status == "done"
    ctl.fit()
    deadline = time.monotonic() + 180

    def live():
        return [s for s in rec.of("sim") if s.get("source") == "fit" and not s.get("final")]
    while time.monotonic() < deadline and ctl.jobs.running and len(live()) < 4:
        time.sleep(0.1)
    assert ctl.jobs.running, f"the fit ended before streaming its candidates: {ctl.jobs.last.as_dict()}"
    updates = live()
    assert len(updates) >= 4, "no live cloth from the fit's own simulations"
    # the candidate is seen while it settles: the steps advance, the cloth moves, and the rate is bounded
    steps = [u["step"] for u in updates]
    assert steps[:4] == sorted(steps[:4]) and len(set(steps)) >= 2
    moved = [np.abs(np.asarray(b["vertices"]) - np.asarray(a["vertices"])).max()
             for a, b in zip(updates, updates[1:]) if len(a["vertices"]) == len(b["vertices"])]
    assert max(moved) > 1e-3
    assert all("fit batch 1, cloth 1 of" in u["label"] for u in updates[:2]), updates[0]["label"]
    t0 = time.monotonic()
    ctl.stop()
    job = ctl.wait(30)
    assert job.status == "cancelled" and time.monotonic() - t0 < 10
    assert not [p for p in multiprocessing.active_children() if p.name == "workbench-fit"]


@pytest.mark.slow
def test_fit_moves_the_sliders_and_shows_the_fitted_cloth(ctl):
    rec = Recorder(ctl)
    ctl.open_file(f"cusick_bdp/{OBJ}")
    assert ctl.wait(120).status == "done"
    before = dict(ctl.params)
    ctl.fit()
    job = ctl.wait(900)
    assert job.status == "done", job.error
    fit = ctl.session.fit
    assert fit["params"]["bending_length_m"] == pytest.approx(ctl.params["bending_length_m"])
    assert ctl.params != before
    d = [p["D"] for p in rec.of("fit")]
    assert len(d) >= 3 and all(np.isfinite(d))
    sims = rec.of("sim")
    assert any(not s.get("final") for s in sims), "no live cloth updates while it settled"
    # live during the fit itself: its candidates' cloth and their D arrive before the fitted drape settles
    order = [(e, p.get("source")) for e, p in rec.events if e in ("sim", "fit")]
    fitted = next(k for k, (e, source) in enumerate(order) if e == "sim" and source is None)
    assert ("sim", "fit") in order[:fitted] and ("fit", None) in order[:fitted]
    final = [s for s in sims if s.get("final")][-1]
    assert final["params"]["bending_length_m"] == pytest.approx(fit["params"]["bending_length_m"])
    residuals = rec.of("residuals")[-1]["levels"]
    rms = [lv["rms_mm"] for lv in residuals if np.isfinite(lv["rms_mm"])]
    assert rms and max(rms) < 60  # a fitted drape is within centimetres of the measured one, level by level
    # the Try on tab's "Current fit" source reads this fit as `workbench tryon --params FIT.json` would
    fitted = ctl._tryon_params("Current fit")
    assert fitted.bending_length == pytest.approx(fit["params"]["bending_length_m"], rel=1e-6)


def test_serve_listens_on_localhost_by_default():
    from workbench.cli import build_parser

    args = build_parser().parse_args(["serve"])
    assert args.host == "127.0.0.1" and args.rig == "virtual"
    assert build_parser().parse_args(["serve", "--host", "0.0.0.0"]).host == "0.0.0.0"


def test_serial_rig_against_the_frame_emulator(tmp_path):
    """--rig serial drives a GRBL frame over a serial port: here the project's pty emulator."""
    from scanner_io.frame.emulator import GrblEmulator

    emu = GrblEmulator(settings={132: 130.0}, time_scale=50.0, start_z_mm=-20.0)
    port = emu.start()
    try:
        c = Controller(rig="serial", rig_options={"port": port, "scale": 0.1}, work_dir=tmp_path)
        c.home()
        assert c.wait(60).status == "done", c.jobs.last.error
        c.go_to_level(3)
        assert c.wait(60).status == "done", c.jobs.last.error
        assert c.rig_status.z_m == pytest.approx(c.rig_status.levels_z_m[3], abs=2e-6)
        assert any(line.startswith("$H") for line in emu.received)  # it really homed over the wire
        c.laser(True)
        c.wait(30)
        assert c.rig_status.laser_on
    finally:
        emu.stop()


def test_residuals_align_the_rotation_of_the_folds(ctl, shared_data):
    """A simulated drape that is the measured one turned by 40 degrees has ~zero residual after alignment."""
    from workbench.app.simulation import level_residuals

    rec = Recorder(ctl)
    ctl.open_file(f"cusick_bdp/{OBJ}")
    assert ctl.wait(120).status == "done"
    levels = rec.of("measured")[0]["levels"]
    mesh = trimesh.load(shared_data / "cusick_bdp" / OBJ, process=False)
    turned = mesh.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.radians(40.0), [0, 0, 1]))
    res = level_residuals(levels, {"mesh": turned})
    assert res["rotation_deg"] == pytest.approx(320.0, abs=1.5)
    rms = [lv["rms_mm"] for lv in res["levels"] if np.isfinite(lv["rms_mm"])]
    assert len(rms) >= 3 and np.median(rms) < 1.5, rms
    unaligned = level_residuals(levels, {"mesh": turned}, n_angles=1)  # only theta = 0
    assert np.median([lv["rms_mm"] for lv in unaligned["levels"] if np.isfinite(lv["rms_mm"])]) > 3 * np.median(rms)


@pytest.fixture(scope="module")
def scanned(shared_data, tmp_path_factory):
    """One Scan (the button's default: hem plan) of a real drape by a controller with a scan catalogue,
    with every event it published; shared by the tests that check what a scan shows and records."""
    tmp = tmp_path_factory.mktemp("scan")
    c = Controller(data_dirs=[shared_data / "cusick_bdp"], work_dir=tmp, rig_options={"scale": 0.1},
                   catalogue=tmp / "catalogue.sqlite")
    assert c.list_scans() == {}
    c.open_file(f"cusick_bdp/{OBJ}")
    assert c.wait(120).status == "done"
    rec = Recorder(c)
    c.scan()
    job = c.wait(600)
    yield c, rec, job
    if c.jobs.running:
        c.stop()
        c.wait(30)


def test_scan_shows_frames_per_level_and_opens_the_result(scanned):
    from scanner_io import levelplan
    from scanner_io import scanfolder as sf

    ctl, rec, job = scanned
    assert job.status == "done", job.error
    measured = rec.of("measured")[-1]
    assert measured["name"].startswith("scan-")
    # the Scan button plans its levels as `workbench scan` does by default: the hem pre-pass, then
    # HEM_PLAN_LEVELS levels from the rig's top level down to the lowest height that hit fabric
    record = sf.read_scan_json(ctl.work_dir / "scans" / measured["name"])
    assert record["level_plan"] == "hem" and record["prepass"] is not None
    planned = [lv["z_m"] for lv in record["levels"]]
    assert len(planned) == levelplan.HEM_PLAN_LEVELS
    assert planned[0] == pytest.approx(max(ctl.rig_status.levels_z_m), abs=2e-6)
    assert planned[-1] == pytest.approx(record["prepass"]["hem_low_z_m"], abs=2e-6)
    frames = rec.of("frames")
    assert len(frames) == len(planned) and all(len(f["images"]) == 4 for f in frames)
    assert [f["z_m"] for f in frames] == pytest.approx(planned, abs=2e-6)
    cams = np.concatenate([lv["camera"] for lv in measured["levels"] if lv["camera"] is not None])
    assert set(np.unique(cams)) >= {0, 1, 2, 3}  # every camera contributed points


def test_scans_are_catalogued_and_open_from_the_catalogue(scanned):
    c, rec, job = scanned
    assert job.status == "done", job.error
    scans = c.list_scans()
    assert len(scans) == 1
    key = next(iter(scans))
    assert c.open_scan("not a scan") is None
    c.open_scan(key)
    job = c.wait(120)
    assert job.status == "done", job.error
    assert c.session.source == scans[key]


def test_stop_interrupts_a_scan_resumably(ctl):
    from scanner_io import scanfolder as sf

    ctl.open_file(f"cusick_bdp/{OBJ}")
    assert ctl.wait(120).status == "done"
    ctl.scan(levels=4)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and "level 1" not in (ctl.jobs.current.message if ctl.jobs.current else ""):
        time.sleep(0.02)
    ctl.stop()
    job = ctl.wait(60)
    assert job.status == "cancelled", (job.status, job.error)
    scans = sorted((ctl.work_dir / "scans").iterdir())
    record = sf.read_scan_json(scans[-1])
    assert record["status"] == sf.SCAN_INTERRUPTED
    assert any(lv["status"] != sf.LEVEL_CAPTURED for lv in record["levels"])  # pending levels are left


@pytest.mark.slow
def test_discover_on_a_whole_sample_set(ctl):
    rec = Recorder(ctl)
    ctl.open_file("cusick_bdp/fabric_03.npz")
    assert ctl.wait(120).status == "done"
    ctl.discover()
    job = ctl.wait(900)
    assert job.status == "done", job.error
    verdict = ctl.session.discover["verdict"]
    assert verdict["cause"] in {"none", "bending_anisotropy", "off_centre", "bias_shear_softness",
                                "nonlinear_bending", "unexplained"}
    assert job.message.startswith(f"verdict: {verdict['cause']}")
    assert any(p["status"] == "running" and p["message"] for p in rec.of("job"))  # progress from the worker
    name, data = ctl.export("report")
    assert json.loads(data)["discover"]["verdict"]["cause"] == verdict["cause"]


# ------------------------------------------------------------------------------------------ try-on
@pytest.fixture
def tryon_ctl(tmp_path):
    """A controller whose data folder holds one parameters JSON: a stiff fabric (c = 35 mm)."""
    import dataclasses

    from sim.params import ClothParams

    data = tmp_path / "data"
    data.mkdir()
    stiff = ClothParams.from_bending_length(0.035, areal_density=0.2)
    (data / "stiff.json").write_text(json.dumps({"cloth_params": dataclasses.asdict(stiff)}))
    (data / "meta.json").write_text(json.dumps({"not": "parameters"}))  # listed only if it holds parameters
    c = Controller(data_dirs=[data], work_dir=tmp_path / "work")
    yield c
    if c.jobs.running:
        c.stop()
        c.wait(30)


def test_tryon_settles_two_fabrics_on_the_same_body(tryon_ctl):
    import multiprocessing

    c = tryon_ctl
    rec = Recorder(c)
    assert list(c.list_param_files()) == ["JSON: data/stiff.json"]
    # sources the controller cannot resolve are refused with a notification, before any job starts
    assert c.tryon(["Current fit", "Sliders"]) is None
    assert "no fit yet" in rec.notes("error")[-1]["body"]
    assert c.tryon(["Sliders", "JSON: data/../../etc/passwd"]) is None
    assert "not a parameters file" in rec.notes("error")[-1]["body"]

    c.set_params(bending_length_m=0.012)
    job = c.tryon(["Sliders", "JSON: data/stiff.json"], garment="a-line", spacing_m=0.07, max_steps=300)
    assert job is not None and c.wait(300).status == "done", c.jobs.last.error
    shown = rec.of("tryon")[-1]
    soft, stiff = shown["results"]
    assert shown["garment"] == "a-line" and [soft["source"], stiff["source"]] == ["Sliders", "JSON: data/stiff.json"]
    assert soft["bending_length_mm"] == pytest.approx(12.0, rel=1e-6)
    assert stiff["bending_length_mm"] == pytest.approx(35.0, rel=1e-6)
    assert np.array_equal(soft["body_vertices"], stiff["body_vertices"])  # the same body for both
    for r in (soft, stiff):
        assert r["garment_vertices"].shape == (r["vertices"], 3) and r["steps"] == 300
        assert r["garment_faces"].max() < r["vertices"]
        assert np.isfinite(r["hem_circumference_mm"]) and r["hem_circumference_mm"] > 500
    assert any("fabric 2 of 2" in (p["message"] or "") for p in rec.of("job"))  # progress from the worker
    assert "hem" in job.message and c.session.tryon is shown
    assert not multiprocessing.active_children()


def test_tryon_stop_ends_the_worker_at_once(tryon_ctl):
    import multiprocessing

    c = tryon_ctl
    c.tryon(["Sliders", "JSON: data/stiff.json"], spacing_m=0.03, max_steps=20000)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and "fabric 1 of 2" not in (c.jobs.current.message if c.jobs.current else ""):
        time.sleep(0.05)
    assert c.jobs.current is not None and "fabric 1 of 2" in c.jobs.current.message
    t0 = time.monotonic()
    c.stop()
    assert c.wait(30).status == "cancelled"
    assert time.monotonic() - t0 < 10
    assert not multiprocessing.active_children()
