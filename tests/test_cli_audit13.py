"""Bad inputs found by the session-13 audit of the command line (docs/audit_session13.md).

DESIGN §5: bad input exits 2 with ONE ``error: ...`` line on stderr and no traceback, and nothing half-written
is left behind. Each test here failed before its fix (exit 1 "internal failure", exit 0 on a nonsense number,
a user's file rewritten, or a second stderr line). Outputs that cannot be written are refused before the work.
Most run ``workbench.cli.main`` in-process (fast); the stderr-line tests run a real subprocess, because
Warp's no-CUDA notice is written by its C library straight to file descriptor 2.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.conftest import REPO, run_cli
from tests.conftest import refused_in_process as _refused
from workbench.cli import main

DEMO = str(REPO / "assets" / "demo_drape.ply")


@pytest.fixture
def folder_json(tmp_path):
    """An existing folder named like a JSON file."""
    path = tmp_path / "result.json"
    path.mkdir()
    return path


def test_json_into_a_folder_is_refused_and_leaves_no_temporary(capsys, folder_json):
    line = _refused(capsys, ["measure", DEMO, "--json", str(folder_json)])
    assert "is a folder" in line
    assert [p.name for p in folder_json.parent.iterdir()] == ["result.json"]  # no .result.json.tmpNNN beside it


def test_json_under_a_file_is_refused(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    line = _refused(capsys, ["measure", DEMO, "--json", str(afile / "out.json")])
    assert "cannot write" in line


def test_unwritable_outputs_are_refused_before_the_fit(capsys, folder_json):
    # refused before the captures are measured: no "fit: measured" progress line, one error line
    for argv in (["fit", DEMO, "--json", str(folder_json)],
                 ["fit", DEMO, "--json", "-", "--export", str(folder_json)]):
        assert "is a folder" in _refused(capsys, argv)


def test_unwritable_mesh_outputs_are_refused_before_the_simulation(capsys, folder_json, tmp_path):
    mesh_dir = tmp_path / "drape.ply"
    mesh_dir.mkdir()
    assert "is a folder" in _refused(capsys, ["simulate", "--bending-length", "0.03", "--out", str(mesh_dir),
                                              "--json", "-"])
    fit_export = tmp_path / "params.json"
    fit_export.write_text("{}")
    assert "is a folder" in _refused(capsys, ["tryon", "--params", str(fit_export), "--out", str(mesh_dir)])
    assert "is a folder" in _refused(capsys, ["measure", DEMO, "--surface", str(mesh_dir), "--json", "-"])


def test_report_under_a_file_is_refused(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert "is a file" in _refused(capsys, ["measure", DEMO, "--report", str(afile / "rep"), "--json", "-"])
    assert "is a file" in _refused(capsys, ["scan", "--out", str(afile / "scan"), "--levels", "2"])


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--bending-length", "0.03", "--max-steps", "0", "--json", "-"], "--max-steps"),
    (["simulate", "--bending-length", "0.03", "--max-steps", "-5", "--json", "-"], "--max-steps"),
    (["simulate", "--bending-length", "0.03", "--sample-diameter", "300", "--pedestal-diameter", "180",
      "--json", "-"], "metres"),
    (["simulate", "--bending-length", "5", "--max-steps", "50", "--json", "-"], "bending length 5 m"),
    (["simulate", "--bending-rigidity", "2e-5", "--density", "1e-7", "--json", "-"], "bending length 2.73 m"),
    (["measure", DEMO, "--smoothing", "nan", "--json", "-"], "--smoothing"),
    (["measure", DEMO, "--smoothing", "inf", "--json", "-"], "--smoothing"),
    (["fit", DEMO, "--mean-weight", "-1", "--json", "-"], "--mean-weight"),
    (["fit", DEMO, "--mean-weight", "nan", "--json", "-"], "--mean-weight"),
    (["fit", DEMO, "--axis-deg", "nan", "--json", "-"], "--axis-deg"),
    (["fit", DEMO, "--max-simulations", "0", "--json", "-"], "--max-simulations"),
    (["fit", DEMO, "--max-captures", "-1", "--json", "-"], "--max-captures"),
    (["discover", DEMO, "--max-captures", "-1", "--json", "-"], "--max-captures"),
    (["scan", "--out", "never-made", "--scale", "nan"], "--scale"),
    (["scan", "--out", "never-made", "--exposure", "0"], "--exposure"),
    (["scan", "--out", "never-made", "--density", "0"], "--density"),
    (["scan", "--out", "never-made", "--density", "nan"], "--density"),
    (["scan", "--out", "never-made", "--timeout", "-1"], "--timeout"),
    (["serve", "--scale", "0", "--port", "18765"], "--scale"),
    (["bench", "sim", "--quick", "--device", "gpu", "--json", "-"], "--device"),
    (["tryon", "--params", "none.json", "--out", "t.glb", "--body", "bust=0.9,bust=1.0"], "twice"),
])
def test_bad_numbers_are_refused(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)  # relative outputs (never-made, t.glb) land in the test's folder
    if argv[0] == "tryon":
        (tmp_path / "none.json").write_text('{"bending_rigidity": 3e-5, "areal_density": 0.2}')
    assert words in _refused(capsys, argv)
    assert not (tmp_path / "never-made").exists()


def test_an_empty_file_is_not_taken_for_an_expert_database(capsys, tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    assert "empty file" in _refused(capsys, ["db", "info", str(empty)])
    assert "empty file" in _refused(capsys, ["fit", DEMO, "--db", str(empty), "--json", "-"])
    assert empty.read_bytes() == b""  # SQLite used to write its schema into it


def _flat_disc(path):
    disc = trimesh.creation.cylinder(radius=0.15, height=1e-3, sections=96)
    top = disc.faces[np.all(disc.vertices[disc.faces][:, :, 2] > 0, axis=1)]
    flat = trimesh.Trimesh(disc.vertices, top, process=True)
    flat.remove_unreferenced_vertices()
    flat.vertices[:, 2] = 0.0
    flat.export(path)
    return str(path)


def test_a_flat_sheet_is_not_fitted(capsys, tmp_path):
    flat = _flat_disc(tmp_path / "flat.ply")
    for command in ("measure", "fit", "discover"):
        assert "no cloth hangs" in _refused(capsys, [command, flat, "--json", "-"])


def test_an_error_after_warp_started_is_one_line():
    # simulate starts Warp first: on a machine without an NVIDIA driver, its C library's no-CUDA notice
    # was a second stderr line before every error (and on a GPU machine there is no notice to drop)
    proc = run_cli("simulate", "--bending-length", "0.03", "--max-steps", "0", "--json", "-", timeout=120)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: --max-steps"), proc.stderr


def test_a_file_that_is_no_npz_gets_no_advice_to_unpickle_it(capsys, tmp_path):
    fake = tmp_path / "fabric_99.npz"
    fake.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))  # a picture renamed .npz
    line = _refused(capsys, ["measure", str(fake), "--json", "-"])
    assert "is not an npz file" in line and "pickle" not in line


def test_tryon_says_when_it_stopped_unsettled(capsys, tmp_path):
    params = tmp_path / "params.json"
    params.write_text('{"bending_rigidity": 3e-5, "areal_density": 0.2}')
    out = tmp_path / "t.glb"
    assert main(["tryon", "--params", str(params), "--out", str(out), "--max-steps", "20"]) == 0
    err = capsys.readouterr().err
    assert "not settled within 20 steps" in err  # the JSON's "converged": false was its only trace
    assert out.is_file()


def test_a_simulated_drape_on_a_short_budget_is_still_measured(capsys):
    # the flat-sheet rule is for files only: after 50 steps the simulated sheet has sagged about 1 mm
    assert main(["simulate", "--bending-length", "0.03", "--max-steps", "50", "--json", "-"]) == 0
    assert '"dc_percent"' in capsys.readouterr().out


def test_db_info_takes_seed_as_every_command_does(capsys):
    # DESIGN §3: every command takes --seed; 'db info --seed 0' was "unrecognized arguments"
    assert main(["db", "info", "--seed", "0", "--json", "-"]) == 0
    assert '"drapes"' in capsys.readouterr().out


def test_an_unprocessed_scan_says_how_to_process_it(capsys, tmp_path):
    scan = tmp_path / "scan"
    scan.mkdir()
    (scan / "scan.json").write_text('{"status": "captured", "levels": []}')  # a --no-process scan's record
    line = _refused(capsys, ["measure", str(scan), "--json", "-"])
    assert f"workbench scan --out {scan} --resume" in line  # was "workbench scan ... finishes by processing it"


def _scan_folder_of(mesh_path, folder, levels_z):
    """A processed scan folder (scan.json + sections.npz as tests/test_measure.py writes one) of a mesh."""
    import json

    from scanner_io.meshio import load_mesh
    from scanner_io.sections import slice_levels

    folder.mkdir()
    secs = slice_levels(load_mesh(mesh_path), levels_z, curtain=True)  # as the scan pipeline: with the hem curtain
    arrays = {"z_m": np.array(levels_z), "coverage": np.array([s.coverage for s in secs])}
    for k, s in enumerate(secs):
        arrays[f"L{k:02d}_xy"] = s.xy
    np.savez(folder / "sections.npz", **arrays)
    (folder / "scan.json").write_text(json.dumps({"status": "processed", "sample": {"name": "demo scan"}}))
    return folder


def test_fit_and_discover_take_a_scan_folder(tmp_path):
    # DESIGN §4: a scan folder is a valid INPUT wherever a sample set is; fit and discover refused it
    # ("has sections but no mesh"). Its surface is measured at the fit levels, which are not the scan's.
    from scanner_io.meshio import load_mesh
    from sim.fitting.capture import FIT_LEVELS_Z_M, measure_at_levels
    from workbench.commands import discover, fit

    scan = _scan_folder_of(DEMO, tmp_path / "scan", [-0.003, -0.014, -0.025, -0.035, -0.046, -0.057])
    (captured,), _ = fit.load_captures(scan, FIT_LEVELS_Z_M, progress=False)
    truth = measure_at_levels(load_mesh(DEMO), None, FIT_LEVELS_Z_M, check=False)
    assert [lv["z_m"] for lv in captured["levels"]] == [lv["z_m"] for lv in truth["levels"]]
    for got, want in zip(captured["levels"], truth["levels"]):
        assert abs(got["a"][0] - want["a"][0]) / 2 < 0.0005  # mean radius per fit level within 0.5 mm (0.18 seen)
    assert captured["nodes"] == truth["nodes"]
    (placed,), _ = discover.load_captures(scan, 0)
    assert len(placed["levels"]) == len(FIT_LEVELS_Z_M)


def test_discover_passes_its_progress_to_the_simulations(monkeypatch):
    # discover printed one line and then nothing for ~50 s: its response batches ran without progress
    import sim.drape
    from sim.discovery.response import SimSettings, simulate_captures

    seen = {}

    def fake_simulate_drapes(params, seeds, **kwargs):
        seen.update(kwargs)
        return sim.drape.BatchResult(drapes=[], seconds=0.0, cpu_seconds=0.0, compile_seconds=0.0,
                                     measure_seconds=0.0, particles_per_drape=0, spacing=0.01, device="cpu")

    monkeypatch.setattr(sim.drape, "simulate_drapes", fake_simulate_drapes)
    assert simulate_captures([], [], [-0.01, -0.02], None, SimSettings(progress=True)) == []
    assert seen.get("progress") is True


def test_the_scan_progress_shows_no_empty_bar_before_the_levels_are_planned():
    import io

    from workbench.commands.scan import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar(stream=stream)
    bar({"stage": "prepass", "message": "pre-pass: z = -3.0 mm", "done": 0, "total": 0})
    bar({"stage": "error", "message": "", "done": 0, "total": 0})
    bar({"stage": "level", "message": "level 0 captured", "done": 1, "total": 4})
    lines = stream.getvalue().splitlines()
    assert lines[0] == "scan: prepass: pre-pass: z = -3.0 mm"  # was "scan [------------------------] 0/0 prepass: ..."
    assert lines[1] == "scan: error"  # was "scan [---...] 0/0 error: " with nothing after it
    assert lines[2] == "scan [######------------------] 1/4 level: level 0 captured"


def test_workbench_version(capsys):
    # 'workbench --version' was "the following arguments are required: COMMAND", exit 2
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith("workbench ")
