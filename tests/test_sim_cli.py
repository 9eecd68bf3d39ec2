"""``workbench simulate`` and ``workbench bench sim`` through a real subprocess (DESIGN §5 contract)."""

from __future__ import annotations

import json

import pytest
import trimesh


def test_simulate_writes_json_and_mesh(cli, tmp_path):
    out, mesh = tmp_path / "sim.json", tmp_path / "drape.ply"
    r = cli("simulate", "--bending-length", "0.025", "--seed", "2", "--spacing", "0.01",
            "--out", str(mesh), "--json", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    for key in ("dc_percent", "nodes", "converged", "steps", "seconds"):
        assert key in data
    assert data["converged"] is True
    assert 30 < data["dc_percent"] < 95
    assert 3 <= data["nodes"] <= 12
    m = trimesh.load(mesh, process=False)
    assert m.vertices[:, 2].max() <= 1e-6 and m.vertices[:, 2].min() < -0.01
    assert data["capture"]["levels"], "the mesh went through the measurement pipeline"


def test_simulate_rigidity_and_density(cli, tmp_path):
    out = tmp_path / "sim.json"
    r = cli("simulate", "--bending-rigidity", "2e-5", "--density", "0.15", "--anisotropy", "2", "--axis-deg", "30",
            "--spacing", "0.01", "--json", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["params"]["bending_length"] == pytest.approx((2e-5 / (0.15 * 9.81)) ** (1 / 3))
    assert data["params"]["bending_ratio"] == 2.0


def test_simulate_selects_the_model(cli, tmp_path):
    # the earlier model stays one option away, and the JSON says which model made the drape
    from sim.params import MODEL_FIELDS, model_settings

    runs = {}
    for name, extra in (("default", []), ("earlier", ["--shear-model", "springs", "--bend-form", "chord"])):
        r = cli("simulate", "--bending-length", "0.015", "--spacing", "0.012", "--json", "-", *extra)
        assert r.returncode == 0, r.stderr
        runs[name] = json.loads(r.stdout)
    # (the ClothParams fields of the model; model_settings' perturbation_scale is the builder's, not a parameter)
    assert {k: runs["default"]["params"][k] for k in MODEL_FIELDS} == {k: model_settings()[k] for k in MODEL_FIELDS}
    assert runs["earlier"]["params"]["shear_model"] == "springs" and runs["earlier"]["params"]["bend_form"] == "chord"
    assert runs["earlier"]["dc_percent"] != runs["default"]["dc_percent"]  # another discrete model, another drape
    bad = cli("simulate", "--bending-length", "0.015", "--json", "-", "--bend-form", "exact")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize("args,needle", [
    (["--bending-length", "-0.02"], "bending-length"),
    (["--bending-rigidity", "1e-5"], "--density"),
    (["--bending-length", "0.02", "--anisotropy", "50"], "anisotropy"),
    (["--bending-length", "0.02", "--pedestal-diameter", "0.35"], "pedestal"),
    (["--bending-length", "0.02", "--spacing", "0.01", "--dt", "0.005"], "time step"),
    (["--bending-length", "0.02", "--device", "tpu"], "device"),
])
def test_simulate_bad_input_exits_2_with_one_line(cli, tmp_path, args, needle):
    r = cli("simulate", *args, "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2
    err = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and needle in err[0], r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_bench_sim_quick(cli, tmp_path):
    out = tmp_path / "bench.json"
    r = cli("bench", "sim", "--quick", "--json", str(out))
    assert r.returncode == 0, r.stderr
    sim = json.loads(out.read_text())["suites"]["sim"]
    assert sim["single"]["runs"][0]["converged"]
    assert all(row["vertex_steps_per_s"] > 0 for row in sim["throughput"])
    assert sim["compile"]["warm_load_seconds"] >= 0


def test_simulate_json_to_stdout_is_pure_json(cli):
    r = cli("simulate", "--bending-length", "0.03", "--spacing", "0.012", "--json", "-")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)  # no Warp banner or progress mixed in
    assert data["converged"] and data["simulation_cpu_seconds"] > 0
