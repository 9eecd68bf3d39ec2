"""Whole-capture measurement: synthetic drapes with known answers, the kezif sections, a real sample set,
and the ``workbench measure`` command."""

import json
import time

import numpy as np
import pytest
import trimesh

from scanner_io.errors import InputError
from scanner_io.measure import analyse_mesh, measure_mesh, measure_sample_set, measure_sections
from scanner_io.meshio import SampleMeta, load_mesh, load_sample_set
from scanner_io.metrics import drape_coefficient
from scanner_io.sections import slice_levels
from scanner_io.synthetic import synthetic_drape, synthetic_shadow_area


def hem_r(phi):
    return 0.125 + 0.012 * np.cos(6 * phi + 0.4)


def hem_z(phi):
    return -0.05 + 0.008 * np.cos(3 * phi)


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_drape(hem_r, hem_z, n_phi=720, n_skirt=12)


def test_synthetic_drape_known_dc_nodes_height(synthetic):
    truth = drape_coefficient(synthetic_shadow_area(hem_r, 720))
    res = measure_mesh(synthetic, SampleMeta(), name="synthetic")
    assert res["dc_percent"] == pytest.approx(truth, abs=0.05)
    assert res["dc_percent_surface"] == pytest.approx(truth, abs=0.1)
    assert res["nodes"] == 6
    assert res["drape_height_mm"] == pytest.approx(58.0, abs=0.01)
    for node in res["node_detail"]:
        assert node["amplitude_mm"] == pytest.approx(12.0, rel=0.05)
    assert len(res["levels"]) == 10
    for level in res["levels"]:
        assert len(level["a"]) == len(level["b"]) == res["order"] + 1 and level["b"][0] == 0.0
        assert level["closed"] and level["z_m"] < 0
    # the lowest level is the hem outline: its Fourier series is the hem radius
    low = res["levels"][-1]
    assert low["a"][0] / 2 == pytest.approx(0.125, abs=2e-4)
    assert np.hypot(low["a"][6], low["b"][6]) == pytest.approx(0.012, abs=3e-4)


def test_rotation_changes_phases_not_measures(synthetic):
    base = analyse_mesh(synthetic)
    turned = synthetic.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(0.7, [0, 0, 1]))
    rot = analyse_mesh(turned)
    assert rot.dc_mesh == pytest.approx(base.dc_mesh, abs=0.1)  # the raster shadow: +-0.1 point
    assert rot.dc_surface == pytest.approx(base.dc_surface, abs=0.03)
    assert len(rot.nodes) == len(base.nodes)
    assert np.allclose(rot.series[4].amplitude()[:13], base.series[4].amplitude()[:13], atol=2e-4)


def test_kezif_sections_six_nodes_and_shadow_area(shared_data):
    data = np.loadtxt(shared_data / "kezif_sections.csv", delimiter=",", skiprows=1)
    theta = data[:, 0]
    z = [-0.015, -0.0183, -0.0217, -0.025]
    res = measure_sections(z, [(theta, data[:, j] / 1000.0) for j in range(1, 5)], SampleMeta(), name="kezif")
    assert res["nodes"] == 6
    assert res["shadow_area_mm2"] == pytest.approx(49681, rel=0.03)
    assert res["hem_extrapolated_to_z_m"] < -0.025
    # without the hem continuation the lowest level alone is 15 % short: the rule is doing the work
    short = measure_sections(z, [(theta, data[:, j] / 1000.0) for j in range(1, 5)], extrapolate_hem=False)
    assert short["shadow_area_mm2"] < 0.9 * 49681


def test_sections_with_a_camera_gap_still_measure(synthetic):
    """A scanner that misses 90 deg at every level: the regularised fit bridges it; DC stays close."""
    full = analyse_mesh(synthetic)
    secs = slice_levels(synthetic, [s.z for s in full.sections])
    cut = [(s.phi[(s.phi < 1.0) | (s.phi > 1.0 + np.pi / 2)], s.r[(s.phi < 1.0) | (s.phi > 1.0 + np.pi / 2)])
           for s in secs]
    res = measure_sections([s.z for s in secs], cut, SampleMeta())
    assert all(not lv["closed"] and lv["coverage"] == pytest.approx(0.75, abs=0.01) for lv in res["levels"])
    assert abs(res["dc_percent"] - full.dc_mesh) < 3.0
    assert 4 <= res["nodes"] <= 7


def test_bad_sections():
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    with pytest.raises(InputError, match="metres"):
        measure_sections([-0.02, -0.03], [(phi, np.full(100, 110.0)), (phi, np.full(100, 115.0))])
    with pytest.raises(InputError, match="below the pedestal top"):
        measure_sections([0.01, -0.03], [(phi, np.full(100, 0.11)), (phi, np.full(100, 0.115))])
    with pytest.raises(InputError, match="levels but"):
        measure_sections([-0.02], [(phi, np.full(100, 0.11)), (phi, np.full(100, 0.115))])


def test_real_sample_set_repeatability_and_agreement(shared_data):
    ss = load_sample_set(shared_data / "cusick_bdp" / "fabric_01.npz")
    out = measure_sample_set(ss)
    s = out["summary"]
    assert s["captures"] == 48
    counts = {int(k): v for k, v in s["nodes_counts"].items()}
    assert sum(counts.values()) == 48 and min(counts) >= 7 and max(counts) <= 10  # README: 7-10 for fabric 1
    assert 1.0 < s["dc_percent_sd"] < 7.0
    assert 30 < s["dc_percent_mean"] < 60
    assert s["dc_agreement"]["fraction_within_0p5"] == 1.0
    assert set(s["dc_by_nodes"]) == set(s["nodes_counts"])


def test_measure_is_fast_on_a_real_capture(shared_data):
    mesh = load_mesh(shared_data / "cusick_bdp" / "obj" / "Fabric_3_Sample_1_Capture_1.obj")
    res = measure_mesh(mesh)  # warm-up
    # fabric 3's meshes hold 7 % less cloth than the flat sample: the area check says so
    assert res["area_ratio_mesh"] == pytest.approx(0.93, abs=0.01) and res["area_check_ok"] is False
    t0 = time.perf_counter()
    for _ in range(3):
        measure_mesh(mesh)
    assert (time.perf_counter() - t0) / 3 < 0.25  # ~50 ms alone; generous for a busy CI machine


def test_cli_demo_and_report(cli, tmp_path):
    proc = cli("measure", "assets/demo_drape.ply", "--json", "-")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    cap = out["captures"][0]
    for key in ("name", "dc_percent", "nodes", "drape_height_mm", "levels"):
        assert key in cap
    assert {"z_m", "a", "b"} <= set(cap["levels"][0])
    assert {"dc_percent_mean", "dc_percent_sd", "nodes_counts"} <= set(out["summary"])
    assert 40 < cap["dc_percent"] < 47 and 7 <= cap["nodes"] <= 10
    assert cap["area_check_ok"] is True
    # a sample-set folder, with a report
    folder = tmp_path / "set"
    folder.mkdir()
    demo = load_mesh("assets/demo_drape.ply")
    for k, angle in enumerate((0.0, 1.0)):
        m = demo.copy()
        m.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
        (folder / f"cap{k}.ply").write_bytes(m.export(file_type="ply"))
    (folder / "meta.json").write_text("{}")
    report = tmp_path / "report"
    proc = cli("measure", str(folder), "--json", str(tmp_path / "out.json"), "--report", str(report), "--order", "20")
    assert proc.returncode == 0, proc.stderr
    out = json.loads((tmp_path / "out.json").read_text())
    assert len(out["captures"]) == 2 and all(c["order"] == 20 for c in out["captures"])
    assert abs(out["captures"][0]["dc_percent"] - out["captures"][1]["dc_percent"]) < 0.05
    assert (report / "cap0.png").stat().st_size > 10_000 and (report / "cap1_surface.ply").exists()
    assert (report / "summary.png").exists()
    proc = cli("measure", "assets/demo_drape.ply", "--levels", "1")
    assert proc.returncode == 2 and proc.stderr.startswith("error: --levels")


def test_scan_folder_input(cli, tmp_path, synthetic):
    """A processed scan folder (scan.json + sections.npz as scanner_io.pipeline writes it) is an INPUT."""
    levels = [-0.01, -0.02, -0.03, -0.04]
    secs = slice_levels(synthetic, levels, curtain=False)
    arrays = {"z_m": np.array(levels), "coverage": np.array([s.coverage for s in secs])}
    for k, s in enumerate(secs):
        arrays[f"L{k:02d}_xy"] = s.xy
    np.savez(tmp_path / "sections.npz", **arrays)
    (tmp_path / "scan.json").write_text(json.dumps({"sample": {"name": "synthetic scan", "pedestal_diameter_m": 0.18}}))
    proc = cli("measure", str(tmp_path), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    cap = json.loads(proc.stdout)["captures"][0]
    assert cap["name"] == "synthetic scan" and len(cap["levels"]) == 4 and cap["nodes"] == 6
    truth = drape_coefficient(synthetic_shadow_area(hem_r, 720))
    assert abs(cap["dc_percent"] - truth) < 3.0  # the hem below -40 mm is continued, not measured
    (tmp_path / "sections.npz").unlink()
    proc = cli("measure", str(tmp_path), "--json", "-")
    assert proc.returncode == 2 and "process the scan first" in proc.stderr


def test_outline_ignores_the_ripples_of_coinciding_hem_levels(shared_data):
    """A high-DC drape has most of its 10 levels in the hem zone, where the curtain makes them near-copies.
    The outline at the farthest-reaching measured level agrees with the mesh's shadow; the plain max over
    the fitted levels would add up their Fourier ripples."""
    from scanner_io.metrics import polar_area

    cap = load_sample_set(shared_data / "cusick_bdp" / "fabric_05.npz").captures[0]
    a = analyse_mesh(cap.mesh, levels=10)
    assert sum(1 for lv in slice_levels(cap.mesh, [s.z for s in a.sections], curtain=False) if not lv.closed) >= 6
    assert abs(a.dc_surface - a.dc_mesh) < 0.1
    _, naive = a.surface.envelope()
    assert drape_coefficient(polar_area(naive)) - a.dc_mesh > 0.2
