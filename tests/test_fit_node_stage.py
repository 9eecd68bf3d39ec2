"""The fit's node-count stage (sim.fitting.node_stage; docs/fitting.md, "Node-count stage"): it runs only where
the verified modal node count misses the measured mode by more than one, keeps to its budget, and with the
stage switched off the fit is the fit without it, bit for bit."""

import math

import numpy as np
import pytest

from scanner_io.meshio import SampleMeta, mesh_from_arrays
from sim.fitting.capture import measure_at_levels
from sim.fitting.fit import Evaluation, FitOptions, fit_captures
from sim.fitting.node_stage import judge, node_count_missed

TIMING = {"seconds", "simulation_seconds", "cpu_seconds", "timing"}


def test_trigger_is_a_miss_by_more_than_one_node():
    assert not node_count_missed(8, 8) and not node_count_missed(7, 8) and not node_count_missed(11, 10)
    assert node_count_missed(7, 9) and node_count_missed(11, 16) and node_count_missed(9, 7)


def _evaluation(per_capture_d, nodes, dc):
    """An Evaluation of 4 seeds whose best seed per capture scores ``per_capture_d``."""
    d = np.column_stack([per_capture_d] + [np.asarray(per_capture_d) + 1.0] * 3)
    sims = [{"nodes": n, "dc_percent": v} for n, v in zip(nodes, dc)]
    return Evaluation(x=np.zeros(2), seeds=[0, 1, 2, 3], sims=sims, d=d, converged=[True] * 4)


def test_judge_needs_nodes_dc_and_objective():
    rng = np.random.default_rng(0)
    base_d = 1e-3 + 1e-4 * rng.random(12)
    base = _evaluation(base_d, [9, 9, 9, 11], [54.5] * 4)
    good = judge(base, _evaluation(base_d - 1e-5, [8, 8, 7, 8], [54.0, 55.0, 54.4, 55.2]), 7, 54.9)
    assert good["accepted"] and good["nodes_sim_mode"] == 8 and good["checks"] == {"nodes": True, "dc": True,
                                                                                  "objective": True}
    # nodes matched but the DC moved 3 points: rejected
    assert judge(base, _evaluation(base_d, [7, 7, 7, 7], [58.0] * 4), 7, 54.9)["checks"]["dc"] is False
    # node mode still 2 off: rejected
    assert not judge(base, _evaluation(base_d, [9, 9, 8, 7], [54.9] * 4), 7, 54.9)["accepted"]
    # every capture's objective worse by far more than the captures' spread of the difference: rejected
    worse = judge(base, _evaluation(base_d + 5e-4 + 1e-5 * rng.random(12), [7] * 4, [54.9] * 4), 7, 54.9)
    assert worse["checks"] == {"nodes": True, "dc": True, "objective": False} and not worse["accepted"]
    # a rise inside 2 standard errors of the paired difference is no rise
    noisy = base_d + 1e-5 * rng.standard_normal(12)
    within = judge(base, _evaluation(noisy, [7] * 4, [54.9] * 4), 7, 54.9)
    assert within["objective_rise_m2"] <= 2 * within["objective_rise_se_m2"] and within["accepted"]


@pytest.fixture(scope="module")
def captures():
    """Three captures draped on a 12 mm grid (other seeds than the fit's) at c = 20 mm, default shear."""
    from sim.drape import simulate_drapes
    from sim.params import ClothParams

    batch = simulate_drapes([ClothParams.from_bending_length(0.020, 0.2)] * 3, [501, 502, 503], spacing=0.012,
                            measure_meshes=False)
    return [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), check=False, name=f"s{d.seed}")
            for d in batch.drapes]


def _fit(caps, stage: bool):
    # the resolution rule off: the captures are the 12 mm grid's own drapes (as in the round-trip tests)
    opts = FitOptions(spacing=0.012, progress=False, refine_below_c_over_h=0, node_stage=stage)
    return fit_captures(caps, SampleMeta(), None, opts, model="isotropic")


def _without(fit, keys):
    return {k: v for k, v in fit.items() if k not in keys}


def test_stage_not_triggered_on_a_match_and_off_switch_is_bit_for_bit(captures):
    on, off = _fit(captures, True), _fit(captures, False)
    q = on["quality"]
    assert abs(q["nodes_sim"] - q["nodes_measured"]) <= 1  # the case is a match
    assert on["node_stage"] == {**on["node_stage"], "enabled": True, "triggered": False}
    assert "node_stage" not in off and "shear_ratio" not in on["params"]
    # nothing else differs: same evaluations, parameters, quality
    assert _without(on, TIMING | {"node_stage"}) == _without(off, TIMING)


def test_stage_triggers_on_a_node_miss_within_its_budget(captures):
    # the same drapes, labelled with 3 more nodes than they have: the measured mode now misses the simulated one
    relabelled = [{**c, "nodes": int(c["nodes"]) + 3} for c in captures]
    on, off = _fit(relabelled, True), _fit(relabelled, False)
    rec = on["node_stage"]
    assert rec["triggered"] and node_count_missed(rec["nodes_measured"], rec["base"]["quality"]["nodes_sim"])
    assert 0 < rec["simulations"] <= FitOptions().node_max_simulations == rec["budget_simulations"]
    assert on["simulations"] == off["simulations"] + rec["simulations"]
    assert on["simulations_per_grid"]["node stage"] == rec["simulations"]
    # its drapes carry the candidates' shear ratio, milder first, and each has a verdict
    shear = [e["shear_ratio"] for e in on["evaluations"] if e.get("stage") == "node"]
    assert shear and shear == sorted(shear, reverse=True) and min(shear) < 1
    assert all("accepted" in c and "reason" in c for c in rec["candidates"])
    # the base fit inside the record is the fit without the stage, bit for bit
    assert rec["base"]["bending_length_m"] == off["params"]["bending_length_m"]
    assert rec["base"]["quality"] == _without(off["quality"], {"sections_example"})
    assert rec["base"]["uncertainty"] == off["uncertainty"]
    if rec["accepted"]:
        last = rec["candidates"][-1]
        assert on["params"]["shear_ratio"] == last["shear_ratio"] < 1 and last["accepted"]
        assert abs(on["quality"]["nodes_sim"] - rec["nodes_measured"]) <= 1
        assert abs(on["quality"]["dc_percent_sim"] - on["quality"]["dc_percent_measured"]) <= 2
    else:
        assert on["params"] == off["params"] and on["quality"]["nodes_sim"] == off["quality"]["nodes_sim"]
        assert not any(c["accepted"] for c in rec["candidates"])
    assert math.isfinite(on["quality"]["objective"])


def test_cli_switch_and_export_of_a_fitted_shear():
    from sim.fitting.export import cloth_params_json, load_cloth_params
    from workbench.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["fit", "x.npz", "--json", "-"]).node_stage is True
    assert parse(["fit", "x.npz", "--json", "-", "--no-node-stage"]).node_stage is False
    plain = cloth_params_json(0.02, 1.3, 10.0, None)
    assert plain == cloth_params_json(0.02, 1.3, 10.0, None, shear_ratio=None)  # without the stage: as before
    fitted = cloth_params_json(0.02, 1.3, 10.0, None, shear_ratio=0.1, softening=0.35)
    assert "shear_ratio" in fitted["fitted"] and "softening" in fitted["fitted"]
    assert "shear_stiffness" not in fitted["assumed"] and "shear_stiffness" in plain["assumed"]
    assert fitted["cloth_params"]["shear_ratio"] == 0.1 and fitted["cloth_params"]["softening"] == 0.35
    assert fitted["simulators"]["in_plane_shear"]["shear_stiffness_N_per_m"] == pytest.approx(
        0.1 * fitted["cloth_params"]["shear_stiffness"])
    import json
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fit.json"
        path.write_text(json.dumps({"export": fitted}))
        p = load_cloth_params(path)
    assert p.shear_ratio == 0.1 and p.softening == 0.35
