"""Fitting building blocks: the vectorised objective, the locked-mean term, quadratic vertices, the plan."""

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.fitting.objective import (amplitude_difference, difference_matrix, fourier_difference,
                                   locked_mean_difference, rotation_aligned_difference, shadow_difference,
                                   shadow_radius)
from sim.fitting.start import quadratic_vertex, scramble_nodes
from test_fit_objective import random_levels


def test_difference_matrix_matches_the_pairwise_objectives():
    rng = np.random.default_rng(0)
    measured = [random_levels(rng) for _ in range(3)]
    simulated = [random_levels(rng) for _ in range(4)]
    pairwise = {"eq9": fourier_difference, "amplitude": amplitude_difference,
                "aligned": lambda m, s: rotation_aligned_difference(m, s).difference}
    for variant, f in pairwise.items():
        expected = np.array([[f(m, s) for s in simulated] for m in measured])
        np.testing.assert_allclose(difference_matrix(measured, simulated, variant), expected, rtol=1e-9)
    with pytest.raises(InputError, match="variant"):
        difference_matrix(measured, simulated, "phase")


def test_locked_weight_zero_ignores_locked_harmonics_only():
    rng = np.random.default_rng(1)
    m = random_levels(rng)
    s = [dict(level) for level in m]
    for level in s:
        level["a"] = list(level["a"])
        level["a"][2] += 0.003  # a different second harmonic
    assert difference_matrix([m], [s], "aligned")[0, 0] > 1e-6
    assert difference_matrix([m], [s], "aligned", locked_weight=0.0)[0, 0] < 1e-15
    # ... which the re-drape-mean term then sees: 0.003 m on every level
    assert locked_mean_difference([m], [s]) == pytest.approx(len(m) * 0.003**2, rel=1e-9)


def test_scrambled_nodes_keep_the_locked_harmonics_and_align_back():
    rng = np.random.default_rng(2)
    levels = random_levels(rng)
    moved = scramble_nodes(levels, rng)
    assert fourier_difference(levels, moved) > 1e-5
    for a, b in zip(levels, moved):
        np.testing.assert_allclose(a["a"][:3], b["a"][:3])
        np.testing.assert_allclose(a["b"][:3], b["b"][:3])
    assert difference_matrix([levels], [moved], "aligned")[0, 0] < 1e-10


@pytest.mark.parametrize("vertex", [(0.3, 0.0), (-0.2, 0.1), (0.05, -0.15)])
def test_quadratic_vertex_recovers_a_quadratic_minimum(vertex):
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.5, 0.5, (12, 2))
    y = 1e-6 + (x[:, 0] - vertex[0]) ** 2 + 2 * (x[:, 1] - vertex[1]) ** 2 + 0.5 * (x[:, 0] - vertex[0]) * (x[:, 1] - vertex[1])
    np.testing.assert_allclose(quadratic_vertex(x, y, (True, True)), vertex, atol=1e-6)
    # 1-D along the first coordinate, the second held at the best point's value
    x1 = np.column_stack([np.linspace(-0.5, 0.5, 5), np.zeros(5)])
    y1 = (x1[:, 0] - vertex[0]) ** 2 + 1e-6
    assert quadratic_vertex(x1, y1, (True, False))[0] == pytest.approx(vertex[0], abs=1e-9)


def test_quadratic_vertex_never_extrapolates_beyond_its_bound():
    x = np.column_stack([np.array([0.0, 0.1, 0.2]), np.zeros(3)])
    y = (x[:, 0] - 1.0) ** 2  # the minimum is far outside the bracket
    assert quadratic_vertex(x, y, (True, False))[0] == pytest.approx(0.2)
    assert quadratic_vertex(x, y, (True, False), extrapolate=0.5)[0] == pytest.approx(0.3)


def test_plan_spans_the_real_fabrics(shared_data):
    from sim.fitting.plan import feng_ranges, make_plan

    ranges = feng_ranges(shared_data / "feng2022_bending.csv")
    plan = make_plan(64, seeds_per_set=3, seed=0, softening_fraction=0.25)
    c = np.array([t["params"]["bending_rigidity"] / (0.2 * 9.81) for t in plan["tasks"]]) ** (1 / 3)
    ratio = np.array([t["params"]["bending_ratio"] for t in plan["tasks"]])
    assert len(plan["tasks"]) == 192 and len({t["seed"] for t in plan["tasks"]}) == 192
    # the plan covers at least the 5-95 % range of the real bending lengths, and ratios up to ~3.5
    assert c.min() <= ranges["bending_length_m"]["p5"] and c.max() >= ranges["bending_length_m"]["p95"]
    assert 1.0 <= ratio.min() and 3.0 < ratio.max() <= 3.5
    assert 0.1 < np.mean(ratio == 1.0) < 0.45  # the isotropic slice
    soft = np.array([t["params"]["softening"] for t in plan["tasks"]])
    assert 0.05 < np.mean(soft > 0) < 0.5 and soft.max() <= 0.35
    with pytest.raises(InputError):
        make_plan(0)


def test_shadow_radius_turns_the_drape_coefficient_into_an_area_equivalent_radius():
    # DC 0: the shadow is the pedestal; DC 100: the flat sample
    np.testing.assert_allclose(shadow_radius([0.0, 100.0], 0.30, 0.18), [0.09, 0.15])
    r = shadow_radius(60.0, 0.30, 0.18)
    area = np.pi * r**2
    assert (area - np.pi * 0.09**2) / (np.pi * (0.15**2 - 0.09**2)) == pytest.approx(0.60)
    # per measured drape against the simulated MEAN shadow radius; zero only where they agree
    d = shadow_difference([60.0, 70.0], [60.0, 70.0])
    mean_r = shadow_radius([60.0, 70.0]).mean()
    np.testing.assert_allclose(d, (shadow_radius([60.0, 70.0]) - mean_r) ** 2)
    assert np.all(shadow_difference([65.0], [65.0, 65.0]) < 1e-20)


def test_hypothesis_runner_drapes_and_measures_each_value():
    from sim.fitting.hypotheses import run

    rows = run(0.02, 0.015, "shear_ratio", [1.0, 0.1], [0])
    assert [r["shear_ratio"] for r in rows] == [1.0, 0.1]
    for r in rows:
        assert r["converged"] and 0 < r["dc_percent"] < 100 and r["nodes"] >= 3
    with pytest.raises(SystemExit, match="not a ClothParams field"):
        run(0.02, 0.015, "stiffness", [1.0], [0])
