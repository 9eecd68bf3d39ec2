"""The measurements of benchmarks/sim_lock15.py (docs/simulator.md, "Is the c = 2 cm shift membrane locking?
(session 13)"): the axial edge strain, the fold counter on material rings, the step budget and the paired table.
numpy only (no simulation)."""

import importlib.util
import pathlib
import sys

import numpy as np
import pytest

from sim.builder import build_drape_model
from sim.params import ClothParams

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lock15():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the study imports benchmarks/study_log.py as a script does
    try:
        spec = importlib.util.spec_from_file_location("sim_lock15", ROOT / "benchmarks" / "sim_lock15.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return mod


@pytest.fixture(scope="module")
def model():
    m, _ = build_drape_model([ClothParams.from_bending_length(0.02)], [0], spacing=0.01)
    return m


def test_axial_strain_of_a_stretched_and_a_compressed_grid(lock15, model):
    rest, moving = model.rest[0], model.moving_nodes()[0]
    assert lock15.axial_strain(model.grid, rest, moving) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    stretched = rest * np.array([1.02, 1.0, 1.0])  # x edges +2 %, y edges unchanged
    top, bottom, p99 = lock15.axial_strain(model.grid, stretched, moving)
    assert top == pytest.approx(0.02) and bottom == pytest.approx(0.0, abs=1e-12) and p99 == pytest.approx(0.02)
    top, bottom, _ = lock15.axial_strain(model.grid, rest * np.array([1.0, 0.97, 1.0]), moving)
    assert bottom == pytest.approx(-0.03) and top == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("m", [7, 9, 11, 14])
def test_ring_folds_counts_the_waves_of_a_fold_field(lock15, model, m):
    """z = -A cos(m phi) ramped outside the clamp: m folds on every ring, harmonic m the strongest; a 6 mm
    cell-scale ripple (harmonic 40, beyond the counter's band) and the ring passing the clamp's staircase do not add
    folds."""
    x = model.rest[0].copy()
    r, phi = np.hypot(x[:, 0], x[:, 1]), np.arctan2(x[:, 1], x[:, 0])
    ramp = np.clip(r - 0.09, 0.0, None) / 0.06
    x[:, 2] = -0.03 * ramp * np.cos(m * phi) - 0.006 * ramp * np.cos(40 * phi)
    for radius in lock15.RING_RADII:
        got = lock15.ring_folds(model.grid, x, radius)
        assert got["folds"] == m and got["strongest_harmonic"] == m
    flat = lock15.ring_folds(model.grid, model.rest[0], 0.12)
    assert flat["peak_to_peak_m"] == pytest.approx(0.0, abs=1e-12)


def test_step_budget_is_the_refinement_budget_stretched_for_a_stiffer_membrane(lock15):
    assert lock15.step_budget(lock15.lock_params(1.0), 0.006) == 40000
    assert lock15.step_budget(lock15.lock_params(1.0), 0.003) == 80000
    assert lock15.step_budget(lock15.lock_params(0.25), 0.006) == 40000  # never shortened
    assert 70000 < lock15.step_budget(lock15.lock_params(4.0), 0.006) < 80000  # dt about halves


def test_table_pairs_seeds_and_the_last_row_wins(lock15):
    def row(scale, h, seed, dc, nodes):
        return {"part": "drape", "scale": scale, "h": h, "seed": seed, "dc": dc, "nodes": nodes, "converged": True,
                "steps": 1, "process_cpu_s": 1.0, "max_cell_shear_deg": 1.0, "max_axial_compression": -0.01,
                "max_axial_stretch": 0.01, "sim_time_s": 0.5,
                "snapshots": [[0.098, 400, 50.0, 12], [0.3, 1200, 55.0, None]]}

    rows = [row(1.0, 0.006, 0, 60.0, 8), row(1.0, 0.003, 0, 99.0, 9), row(1.0, 0.003, 0, 62.0, 9),
            row(1.0, 0.006, 1, 61.0, 8), row(1.0, 0.003, 1, 61.0, 8), row(1.0, 0.006, 2, 70.0, 9)]
    (e,) = lock15.table(rows, seeds=range(3))
    assert e["seeds_paired"] == [0, 1]
    assert e["change_6_to_3mm"] == pytest.approx([1.0, 1.0])  # differences 2 and 0
    assert e["node_change_6_to_3mm"] == pytest.approx([0.5, 0.5]) and e["same_nodes"] == 1
    assert e["6mm"]["n"] == 3 and e["3mm"]["nodes"] == {"8": 1, "9": 1}
    assert lock15.verdict([e]).startswith("incomplete")
    drop = e["6mm"]["nodes_over_the_drop"]
    assert drop["0.1"] == [12.0, 3]  # the snapshot taken for 0.1 s
    assert drop["0.2"] == [None, 0]  # none taken, not yet converged: left out
    assert drop["0.3"] == [None, 0]  # an unmeasurable mesh: left out
    assert drop["0.6"] == [pytest.approx(25 / 3), 3]  # converged at 0.5 s: the final counts 8, 8, 9


def test_log_slope_reads_the_change_per_doubling(lock15):
    tab = [{"scale": k, "change_6_to_3mm": [1.0 + 0.5 * np.log2(k), 0.3]} for k in (0.25, 1.0, 4.0)]
    slope, se = lock15.log_slope(tab)
    assert slope == pytest.approx(0.5) and se == pytest.approx(0.3 / np.sqrt(8.0))


def test_ring_snapshot_takes_the_nearest_check_or_the_converged_drape(lock15):
    dt = 1e-4  # checks every 200 steps = 0.02 s
    trace = [{"t_s": 200 * k * dt, "steps": 200 * k, "nodes": k, "rings": {}} for k in range(1, 6)]
    row = {"nodes": 9, "final_rings": {"14cm": {"folds": 9}}, "steps": 1000, "trace": trace}
    assert lock15._ring_snapshot(row, 0.061)["nodes"] == 3  # the check at 0.06 s
    assert lock15._ring_snapshot(row, 0.2)["nodes"] == 9  # converged at 0.1 s: the final drape
    assert lock15._ring_snapshot(row, None)["nodes"] == 9
    gappy = {**row, "trace": trace[:1] + trace[4:]}
    assert lock15._ring_snapshot(gappy, 0.05) is None  # no check within half an interval
