"""The open findings of the session-13 command-line audit, closed in session 14 (docs/audit_session13.md).

Each test failed before its fix: measure said nothing of an assumed density; a coarse scan's low DC came without
a warning; ``simulate --shear-ratio 0`` ran a lattice without shear stiffness; ``db build --out`` into a place
that takes no file was "not a readable expert database"; and output files refused a missing folder that folder
outputs (scan --out, --report) and every writer (scanner_io.atomic) make.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from scanner_io.meshio import SampleMeta
from tests.conftest import REPO, SHARED_DATA, run_cli
from tests.conftest import refused_in_process as _refused
from workbench.cli import check_output_file, check_output_folder, main

DEMO = str(REPO / "assets" / "demo_drape.ply")
STUDY = REPO / "benchmarks" / "results" / "scan_coarse16.jsonl"


def _measure(capsys, path: Path) -> tuple[dict, str]:
    assert main(["measure", str(path), "--json", "-"]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


# 1. measure's assumed density ------------------------------------------------------------------------------


def _demo_set(tmp_path: Path, meta: dict | None) -> Path:
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "demo.ply").write_bytes(Path(DEMO).read_bytes())
    if meta is not None:
        (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def test_measure_says_when_the_density_is_the_default(capsys, tmp_path):
    for path in (DEMO, _demo_set(tmp_path, {})):  # a bare mesh file, and a meta.json without a density
        out, err = _measure(capsys, path)
        assert out["meta"]["areal_density_kg_m2"] == 0.2 and out["meta"]["areal_density_assumed"] is True
        assert len(out["warnings"]) == 1 and "areal_density_kg_m2 0.2 is assumed" in out["warnings"][0]
        assert err.count("measure: warning: areal_density_kg_m2 0.2 is assumed") == 1, err


@pytest.mark.parametrize("density", [0.31, None])
def test_a_stated_density_is_not_said_to_be_assumed(capsys, tmp_path, density):
    out, err = _measure(capsys, _demo_set(tmp_path, {"areal_density_kg_m2": density}))
    assert out["meta"]["areal_density_kg_m2"] == density and out["meta"]["areal_density_assumed"] is False
    assert out["warnings"] == [] and "warning" not in err


def test_the_shared_npz_density_is_assumed():
    npz = SHARED_DATA / "cusick_bdp" / "fabric_01.npz"
    if not npz.is_file():
        pytest.skip(f"{npz} is not here")
    from scanner_io.meshio import load_sample_set

    assert load_sample_set(npz, check=False).meta.areal_density_assumed  # the data give no density


def test_the_meta_of_a_measure_json_reads_back(capsys, tmp_path):
    # fit and discover read a measure JSON's meta with SampleMeta.from_dict, which refuses unknown keys
    for path in (DEMO, _demo_set(tmp_path, {"areal_density_kg_m2": 0.25})):
        out, _ = _measure(capsys, path)
        meta = SampleMeta.from_dict(out["meta"])
        assert meta.to_dict() == out["meta"]
    assert not SampleMeta.from_dict({"areal_density_kg_m2": None, "areal_density_assumed": True}).areal_density_assumed
    with pytest.raises(Exception, match="true or false"):
        SampleMeta.from_dict({"areal_density_kg_m2": 0.2, "areal_density_assumed": "yes"})
    measured = tmp_path / "m.json"
    assert main(["measure", DEMO, "--json", str(measured)]) == 0
    capsys.readouterr()
    from workbench.commands.fit import load_captures

    _, meta = load_captures(measured, [-0.01, -0.02], progress=False)
    assert meta.areal_density_assumed


# 2. a coarse scan's low DC ------------------------------------------------------------------------------------


def test_a_coarse_scan_says_its_dc_reads_low(tmp_path):
    out = tmp_path / "scan"
    proc = run_cli("scan", "--out", str(out), "--levels", "3", "--scale", "0.05", "--quiet",
                   "--catalogue", str(tmp_path / "c.sqlite"), "--json", "-", timeout=300)
    assert proc.returncode == 0, proc.stderr
    scan = json.loads(proc.stdout)["metrics"]["scan"]
    coarse = [w for w in scan["warnings"] if "sample the hem coarsely" in w]
    assert len(coarse) == 1 and scan["coverage_step_max"] > 0.5
    assert proc.stderr.count("scan: warning: the levels sample the hem coarsely") == 1, proc.stderr
    assert any("sample the hem coarsely" in w for w in json.loads((out / "metrics.json").read_text())["scan"]["warnings"])


def test_the_coarse_warning_separates_the_study_runs():
    # the study's scans of the demo drape (mesh: DC 43.3 %): warned exactly where the DC reads >= 1 point low
    from scanner_io.pipeline import coarse_levels_warning

    runs = [json.loads(line) for line in STUDY.read_text().splitlines() if line.strip()]
    assert len(runs) >= 8
    for run in runs:
        _, warning = coarse_levels_warning([z / 1000 for z in run["level_z_mm"]], run["level_coverage"])
        low = 43.3 - run["dc_percent"]
        assert (warning is not None) == (low >= 1.0), (run["levels"], run["scale"], low)


def test_scan_help_says_what_the_defaults_cost(capsys):
    with pytest.raises(SystemExit) as done:
        main(["scan", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "tens of minutes" in text and "--scale 0.25 --levels 8 is the quick run" in text
    assert "24 MP" in text and "25 s of CPU" in text


# 4. simulate --shear-ratio 0 ------------------------------------------------------------------------------------


def test_no_shear_stiffness_is_refused():
    # at 0 the lattice keeps only axial springs, which have shear modes of zero energy (a mechanism)
    proc = run_cli("simulate", "--bending-length", "0.03", "--shear-ratio", "0", "--json", "-", timeout=120)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: shear_ratio must be a positive"), proc.stderr
    from scanner_io.errors import InputError
    from sim.params import ClothParams

    for bad in ({"shear_ratio": -0.1}, {"shear_stiffness": 0.0}):
        with pytest.raises(InputError, match="no in-plane shear stiffness"):
            ClothParams.from_bending_length(0.02, **bad).validate()
    # the smallest values fit (node stage 0.03) and discover (catalogue 0.02) try still validate
    for ratio in (0.02, 0.03):
        ClothParams.from_bending_length(0.02, shear_ratio=ratio).validate()


# 5. db build --out where no file can be written -------------------------------------------------------------


def test_an_unwritable_database_is_said_to_be_an_output(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for argv in (["db", "build", "--out", str(afile / "x.sqlite"), "--sets", "1", "--seeds-per-set", "1"],
                 ["db", "ingest", str(tmp_path / "plan.json"), str(tmp_path / "x.npz"), "--out", str(afile / "x.sqlite")]):
        line = _refused(capsys, argv)
        assert line.startswith(f"error: cannot write {afile / 'x.sqlite'}") and "readable" not in line
    from scanner_io.errors import InputError
    from sim.fitting.expert_db import ExpertDatabase

    with pytest.raises(InputError, match="cannot write expert database"):  # the library's own words too
        ExpertDatabase(afile / "x.sqlite", create=True)


# 6. missing parent folders of outputs -------------------------------------------------------------------------


def test_every_output_makes_its_missing_folders(capsys, tmp_path):
    json_out, surface = tmp_path / "a" / "b" / "m.json", tmp_path / "c" / "d" / "s.ply"
    check_output_file(str(json_out))  # refused before: "folder ... does not exist"
    check_output_folder(str(tmp_path / "e" / "f" / "scan"), "--out")  # as scan --out always did
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the checks create nothing
    assert main(["measure", DEMO, "--json", str(json_out), "--surface", str(surface)]) == 0
    capsys.readouterr()
    assert json.loads(json_out.read_text())["captures"] and surface.stat().st_size > 0
    plan = tmp_path / "g" / "plan.json"
    assert main(["db", "plan", "--out", str(plan), "--sets", "2", "--seeds-per-set", "1"]) == 0
    assert json.loads(plan.read_text())["tasks"]


def test_a_path_under_a_file_is_still_refused(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert "afile is a file" in _refused(capsys, ["measure", DEMO, "--json", str(afile / "x" / "m.json")])
    assert "is a file" in _refused(capsys, ["measure", DEMO, "--json", "-", "--report", str(afile / "x" / "rep")])


@pytest.mark.skipif(os.geteuid() == 0, reason="as root, chmod does not stop a write")
def test_a_read_only_folder_is_refused(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert "cannot write" in _refused(capsys, ["measure", DEMO, "--json", str(ro / "x" / "m.json")])
    finally:
        ro.chmod(0o700)



def test_fit_takes_the_density_the_input_states(tmp_path, capsys):
    """fit's known density is the loaded input's (meta.json, a measure JSON's meta); it used to look only for a
    meta.json file beside the input, so a measure JSON or a scan made with --density counted as unknown."""
    from sim.fitting.capture import FIT_LEVELS_Z_M
    from workbench.commands.fit import load_captures, stated_density

    stated, bare = tmp_path / "stated", tmp_path / "bare"
    for folder in (stated, bare):
        folder.mkdir()
        (folder / "drape.ply").write_bytes(Path(DEMO).read_bytes())
    (stated / "meta.json").write_text(json.dumps({"areal_density_kg_m2": 0.15}))
    assert stated_density(load_captures(stated / "drape.ply", FIT_LEVELS_Z_M, progress=False)[1]) == 0.15
    assert stated_density(load_captures(bare / "drape.ply", FIT_LEVELS_Z_M, progress=False)[1]) is None

    measured, _ = _measure(capsys, stated / "drape.ply")
    (tmp_path / "m.json").write_text(json.dumps(measured))
    assert stated_density(load_captures(tmp_path / "m.json", FIT_LEVELS_Z_M, progress=False)[1]) == 0.15
    del measured["meta"]["areal_density_assumed"]  # a measure JSON written before the flag: 0.2 may be assumed
    (tmp_path / "old.json").write_text(json.dumps(measured))
    assert stated_density(load_captures(tmp_path / "old.json", FIT_LEVELS_Z_M, progress=False)[1]) is None
