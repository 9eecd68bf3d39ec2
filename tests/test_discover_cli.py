"""End to end: a synthetic sample set hides a cause, `workbench discover` must find it from the folder alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim.discovery.synthetic import draw_truth, make_sample_set, write_sample_set

REPO = Path(__file__).resolve().parents[1]


def test_generator_hides_the_truth_and_captures_differ(tmp_path):
    rng = np.random.default_rng(5)
    truth = draw_truth(rng, causes=("none",), strength=0.0)
    meshes, meta = make_sample_set(truth, n_captures=3, seed=1, spacing=0.012, max_steps=12000)
    folder = write_sample_set(tmp_path / "set", meshes, meta)
    assert sorted(p.name for p in folder.iterdir()) == ["capture_01.ply", "capture_02.ply", "capture_03.ply",
                                                         "meta.json"]
    assert set(json.loads((folder / "meta.json").read_text())) == {"sample_diameter_m", "pedestal_diameter_m",
                                                                   "areal_density_kg_m2", "warp_angle_deg"}
    v = [m.vertices for m in meshes]
    assert all(len(x) == len(v[0]) for x in v)
    assert np.abs(v[0] - v[1]).max() > 1e-3  # other seed and placement: another drape, not a copy
    with pytest.raises(ValueError):
        make_sample_set(truth, n_captures=2)


def test_draw_truth_spans_the_catalogue():
    rng = np.random.default_rng(0)
    truths = [draw_truth(rng) for _ in range(60)]
    assert {t.cause for t in truths} == {"none", "bending_anisotropy", "off_centre", "bias_shear_softness",
                                         "nonlinear_bending"}
    ratios = [t.params["ratio"] for t in truths if t.cause == "bending_anisotropy"]
    assert min(ratios) < 1.5 and max(ratios) > 2.2
    assert all(t.params == {} for t in truths if t.cause == "none")


@pytest.mark.slow
def test_discover_names_a_hidden_anisotropy(tmp_path, cli):
    rng = np.random.default_rng(2024)
    # design v1 (ratio 3.0, inside the response references): the case this CLI test was validated on
    truth = draw_truth(rng, causes=("bending_anisotropy",), strength=1.0, design="v1")
    meshes, meta = make_sample_set(truth, n_captures=6, seed=7)
    folder = write_sample_set(tmp_path / "set", meshes, meta)
    out = tmp_path / "out.json"
    res = cli("discover", str(folder), "--json", str(out), "--report", str(tmp_path / "report"), "--seed", "1")
    assert res.returncode == 0, res.stderr
    result = json.loads(out.read_text())
    assert {"rms_radial_mm"} <= set(result["baseline"])
    for c in result["candidates"]:
        assert {"cause", "params", "rms_radial_mm", "gain", "significant"} <= set(c)
    assert result["not_evaluated"] == []
    assert {"bias_shear_softness", "nonlinear_bending"} <= {c["cause"] for c in result["candidates"]}
    # meshes in: the placement is read off them, and off_centre is judged on it
    assert any(c["cause"] == "off_centre" and c.get("method", "").startswith("placement") for c in result["candidates"])
    assert result["baseline"]["bending_length_refinement"]["refined"]
    v = result["verdict"]
    assert v["cause"] == truth.cause
    d = (v["params"]["axis_deg"] - truth.params["axis_deg"] + 90) % 180 - 90
    assert abs(d) < 15
    # the ratio re-fitted on twins at the captures' placements (anisotropy_twins); the candidate keeps the first
    an = next(c for c in result["candidates"] if c["cause"] == "bending_anisotropy")
    assert v["ratio_estimate"]["first_estimate_ratio"] == pytest.approx(an["params"]["ratio"])
    assert abs(v["params"]["ratio"] / truth.params["ratio"] - 1) < 0.2
    assert v["gain"] > 0
    assert (tmp_path / "report" / "index.html").is_file() and (tmp_path / "report" / "spectrum.png").is_file()


def test_discover_refuses_a_single_capture(tmp_path, cli):
    out = tmp_path / "out.json"
    res = cli("discover", str(REPO / "assets" / "demo_drape.ply"), "--json", str(out))
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and "3 captures" in res.stderr and "Traceback" not in res.stderr
    assert not out.exists()
    res = cli("discover", str(tmp_path / "missing"), "--json", str(out))
    assert res.returncode == 2 and "does not exist" in res.stderr
