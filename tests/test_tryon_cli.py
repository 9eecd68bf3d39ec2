"""``workbench tryon`` through a real subprocess (DESIGN §5: ``workbench tryon --params FIT.json
[--garment skirt] --out MESH``): GLB and PLY output, metrics JSON, clean errors on bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from sim.fitting.export import cloth_params_json

FAST = ("--spacing", "0.06", "--length", "0.3", "--max-steps", "400")


def garment_top(mesh) -> float:
    return float(mesh.vertices[:, 2].max())


@pytest.fixture
def fit_json(tmp_path):
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"model": "base", "export": cloth_params_json(0.02, 1.0, 0.0, 0.2)}))
    return path


@pytest.mark.parametrize("garment", ["skirt", "dress"])
def test_tryon_writes_glb_with_garment_and_body_and_metrics(cli, tmp_path, fit_json, garment):
    out, js = tmp_path / "fitting.glb", tmp_path / "tryon.json"
    r = cli("tryon", "--params", str(fit_json), "--garment", garment, "--out", str(out), "--json", str(js), *FAST)
    assert r.returncode == 0, r.stderr
    scene = trimesh.load(out)
    assert set(scene.geometry) == {"garment", "body"}
    data = json.loads(js.read_text())
    mesh = scene.geometry["garment"]
    assert len(mesh.vertices) == data["vertices"]
    assert data["bending_length_mm"] == pytest.approx(20.0, rel=1e-6)
    for key in ("penetration_max_mm", "strain_max_percent", "strain_principal_max_percent",
                "strain_principal_compression_p99_percent", "hem_circumference_mm", "hem_nodes"):
        assert key in data["metrics"]
    assert data["garment"] == garment
    if garment == "skirt":
        # the skirt started flat at the waist and has begun to fall (400 steps are 0.4 s)
        assert data["metrics"]["hem_height_mm"][1] / 1000 < data["waist_height_m"] - 0.02
        assert garment_top(mesh) <= data["waist_height_m"] + 0.005
    else:  # the dress hangs from the shoulders (83 % of the height is the top of the torso) past the waist
        assert garment_top(mesh) == pytest.approx(0.83 * data["body"]["height"], abs=0.01)
        assert data["metrics"]["hem_height_mm"][0] / 1000 < data["waist_height_m"] - 0.25
        assert data["seam_vertex_pairs"] > 0 and data["metrics"]["penetration_max_mm"] <= 2.0


def test_tryon_writes_ply_of_both_meshes(cli, tmp_path, fit_json):
    out = tmp_path / "fitting.ply"
    r = cli("tryon", "--params", str(fit_json), "--garment", "a-line", "--body", "height=1.6,waist=0.75,hip=1.0,bust=0.9",
            "--out", str(out), *FAST)
    assert r.returncode == 0, r.stderr
    mesh = trimesh.load(out, process=False)
    colours = np.unique(mesh.visual.vertex_colors[:, :3], axis=0)
    assert len(colours) == 2  # garment and body
    # the mannequin is built for the asked height: its shoulders are at 83 % of it
    assert mesh.vertices[:, 2].max() == pytest.approx(0.83 * 1.6, rel=1e-3)


@pytest.mark.parametrize("content, needle", [
    ("{not json", "cannot read parameters"),
    ('{"model": "base"}', "no cloth parameters"),
    ('{"cloth_params": {"bending_rigidity": -1, "areal_density": 0.2}}', "bending_rigidity"),
])
def test_bad_params_file_is_one_line_exit_2(cli, tmp_path, content, needle):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    r = cli("tryon", "--params", str(bad), "--out", str(tmp_path / "x.glb"))
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["--out", "x.txt"], ".glb"),
    (["--out", "x.glb", "--body", "height=168"], "--body"),
    (["--out", "x.glb", "--length", "2.0"], "length"),
    (["--out", "x.glb", "--garment", "kimono"], "invalid choice"),
])
def test_bad_options_are_one_line_exit_2(cli, tmp_path, fit_json, args, needle):
    r = cli("tryon", "--params", str(fit_json), *args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: ") and needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.glb").exists()


def test_missing_params_file(cli, tmp_path):
    r = cli("tryon", "--params", str(tmp_path / "nope.json"), "--out", str(tmp_path / "x.glb"))
    assert r.returncode == 2 and "cannot read parameters" in r.stderr
