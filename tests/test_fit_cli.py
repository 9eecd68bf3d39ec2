"""``workbench fit``: the JSON contract on a small, fast case, the exported parameters, and bad input."""

import json

import numpy as np
import pytest

from sim.fitting.capture import FIT_LEVELS_Z_M

SPACING = 0.015


@pytest.fixture(scope="module")
def small_case(tmp_path_factory):
    """A coarse database (6 drapes) and a measure JSON of two re-drapes of a fabric not in it."""
    from scanner_io.meshio import SampleMeta, mesh_from_arrays
    from sim.drape import simulate_drapes
    from sim.fitting.build import ingest_npz
    from sim.fitting.capture import measure_at_levels
    from sim.fitting.gpu_batch import save_batch, simulate_tasks
    from sim.fitting.plan import make_plan
    from sim.params import ClothParams

    folder = tmp_path_factory.mktemp("fitcase")
    plan = make_plan(3, seeds_per_set=2, seed=5, spacing_m=SPACING, isotropic_fraction=1.0, max_steps=8000)
    save_batch(simulate_tasks(plan["tasks"], SPACING, max_steps=8000), folder / "b.npz")
    ingest_npz([folder / "b.npz"], plan, folder / "db.sqlite", progress=False)
    truth = ClothParams.from_bending_length(0.021, 0.2)
    batch = simulate_drapes([truth] * 2, [901, 902], spacing=SPACING, measure_meshes=False, max_steps=8000)
    caps = [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), name=f"c{d.seed}", check=False)
            for d in batch.drapes]
    (folder / "measure.json").write_text(json.dumps({"captures": caps}))
    return folder, caps


def _fit(cli, folder, *extra):
    # c = 21 mm is 1.4 spacings of this 15 mm grid: the resolution rule would refine; the contract test keeps
    # one grid (the rule's own tests: test_fit_resolution.py)
    return cli("fit", str(folder / "measure.json"), "--db", str(folder / "db.sqlite"), "--json", "-",
               "--rounds", "1", "--seeds-per-candidate", "1", "--final-seeds", "2", "--model", "isotropic",
               "--refine-below", "0", *extra)


@pytest.mark.slow
def test_fit_json_contract_and_export(small_case, cli, tmp_path):
    folder, caps = small_case
    export = tmp_path / "params.json"
    res = _fit(cli, folder, "--seed", "3", "--export", str(export))
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)  # stdout holds only the JSON (Warp's logs go to stderr)
    assert out["model"] == "isotropic"
    for key in ("rms_radial_mm", "dc_percent_measured", "dc_percent_sim", "nodes_measured", "nodes_sim"):
        assert key in out["quality"]
    # the budget accounting: every star point (3 per round; a round repeats unshrunk while the minimum is not
    # bracketed) was simulated with one seed, then the verification point with the 2 final seeds
    star_points = len(out["evaluations"])
    assert star_points >= 3 and star_points % 3 == 0
    assert out["simulations"] == star_points * 1 + 2 and out["seconds"] > 0
    c = out["params"]["bending_length_m"]
    assert 0.015 < c < 0.03  # one coarse round from a 3-set database: a sanity range, not the accuracy test
    assert out["quality"]["dc_percent_measured"] == pytest.approx(np.mean([k["dc_percent"] for k in caps]))
    # no density was given: B is not reported, only B/w
    assert out["params"]["bending_rigidity_Nm"] is None
    assert "bending_rigidity" in out["not_measured"] and "damping" in out["not_measured"]
    assert out["params"]["bending_rigidity_per_density_m4_s2"] == pytest.approx(9.81 * c**3)
    from sim.fitting.export import load_cloth_params

    for path in (export,):
        p = load_cloth_params(path)
        assert p.bending_length == pytest.approx(c, rel=1e-9)
    # with a known density, B is reported
    res = _fit(cli, folder, "--density", "0.15")
    out = json.loads(res.stdout)
    assert out["params"]["bending_rigidity_Nm"] == pytest.approx(0.15 * 9.81 * out["params"]["bending_length_m"] ** 3)
    # the database records the simulator model it was built with; this one is this code's
    from sim.params import model_settings

    assert out["input"]["database_model"] == model_settings() and "database_model_warning" not in out["input"]


@pytest.mark.slow
def test_fit_warns_when_the_database_is_another_model(small_case, cli, tmp_path):
    import shutil

    from sim.fitting.expert_db import ExpertDatabase
    from sim.params import model_settings

    folder, _ = small_case
    other = {**model_settings(), "shear_model": "springs", "bend_form": "chord"}
    shutil.copytree(folder, tmp_path / "case")
    with ExpertDatabase(tmp_path / "case" / "db.sqlite") as db:
        db.set_meta("model", other)
    res = _fit(cli, tmp_path / "case")
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert out["input"]["database_model"] == other
    assert "another simulator" in out["input"]["database_model_warning"]
    assert "fit: warning:" in res.stderr and "workbench db build" in res.stderr


def _capture(levels):
    return {"name": "x", "dc_percent": 40.0, "nodes": 7, "levels": levels}


def _level(z, order=8, r=0.12):
    a = [2 * r] + [0.0] * order
    a[7] = 0.01
    return {"z_m": z, "a": a, "b": [0.0] * (order + 1)}


@pytest.mark.parametrize("levels,message", [
    ([_level(-0.02)], "only one level"),
    ([{**_level(-0.02), "a": [float("nan")] * 9}, _level(-0.03)], "NaN"),
    ([_level(0.01), _level(-0.03)], "below the pedestal top"),
])
def test_bad_measure_json_is_refused(tmp_path, cli, levels, message):
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"captures": [_capture(levels)]}))
    res = cli("fit", str(path), "--json", "-")
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("error:") and message in res.stderr and "Traceback" not in res.stderr


def test_mesh_not_on_a_pedestal_is_refused(tmp_path, cli):
    import trimesh

    # a flat disc hanging 5 cm below where the pedestal top should be
    disc = trimesh.creation.cylinder(radius=0.15, height=0.001, sections=64)
    disc.apply_translation([0, 0, -0.05])
    path = tmp_path / "floating.ply"
    disc.export(path)
    res = cli("fit", str(path), "--json", "-")
    assert res.returncode == 2 and res.stderr.startswith("error:") and "Traceback" not in res.stderr


def test_missing_input_and_database(tmp_path, cli):
    res = cli("fit", str(tmp_path / "nothing.npz"), "--json", "-")
    assert res.returncode == 2 and "does not exist" in res.stderr
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"captures": [_capture([_level(z) for z in FIT_LEVELS_Z_M])]}))
    res = cli("fit", str(path), "--db", str(tmp_path / "none.sqlite"), "--json", "-")
    assert res.returncode == 2 and "db build" in res.stderr


def test_negative_shadow_weight_is_refused(tmp_path, cli):
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"captures": [_capture([_level(z) for z in FIT_LEVELS_Z_M])]}))
    res = cli("fit", str(path), "--json", "-", "--shadow-weight", "-1")
    assert res.returncode == 2 and "--shadow-weight" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.slow
def test_resolution_rule_through_the_cli(small_case, cli):
    """The CLI's rule options reach the fit: with the limit raised to 3 spacings, c = 21 mm on this 15 mm grid
    is refined to the given 10 mm grid, and the JSON says so. The node-count stage is off: the truth is the
    15 mm grid's own drape (6 nodes), the 10 mm verification drapes 8, and the stage would then try a lower
    shear (measured: it accepts shear_ratio 0.1 here, a false positive of the grid change, docs/fitting.md)."""
    folder, _ = small_case
    res = cli("fit", str(folder / "measure.json"), "--db", str(folder / "db.sqlite"), "--json", "-",
              "--rounds", "1", "--seeds-per-candidate", "1", "--final-seeds", "2", "--model", "isotropic",
              "--refine-below", "3", "--fine-spacing", "0.01", "--no-node-stage")
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    r = out["resolution"]
    assert r["refined"] and r["search_spacing_m"] == pytest.approx(SPACING) and r["c_over_h_limit"] == 3
    assert out["spacing_m"] == pytest.approx(0.01) and r["final_spacing_m"] == pytest.approx(0.01)
    assert set(out["simulations_per_grid"]) == {"15 mm", "10 mm"}
    assert sum(out["simulations_per_grid"].values()) == out["simulations"]
    assert sorted({round(e["spacing_m"], 6) for e in out["evaluations"]}) == pytest.approx([0.01, SPACING])


@pytest.mark.parametrize("flag, value", [("--refine-below", "-1"), ("--refine-below", "nan"),
                                         ("--fine-spacing", "0.0005"), ("--fine-spacing", "0"),
                                         ("--fine-spacing", "0.006")])  # not finer than the 6 mm database
def test_bad_resolution_options_are_refused(tmp_path, cli, flag, value):
    path = tmp_path / "m.json"
    path.write_text(json.dumps({"captures": [_capture([_level(z) for z in FIT_LEVELS_Z_M])]}))
    res = cli("fit", str(path), "--json", "-", flag, value)
    assert res.returncode == 2 and flag in res.stderr and "Traceback" not in res.stderr
