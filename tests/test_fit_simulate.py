"""The fit's batch of candidates (sim.fitting.simulate): from flat it is the simulator's own drape, and a warm
start from a neighbouring equilibrium reaches the same kind of equilibrium in far fewer steps."""

import numpy as np
import pytest

from sim.params import ClothParams

SPACING = 0.015  # coarse: the whole file runs in a few seconds


@pytest.fixture(scope="module")
def flat_pair():
    from sim.fitting.simulate import drape_candidates

    params = [ClothParams.from_bending_length(c, 0.2).validate() for c in (0.020, 0.021)]
    drapes, _ = drape_candidates(params, [3, 3], SPACING, max_steps=20000)
    return params, drapes


def test_flat_start_is_the_simulators_drape(flat_pair):
    from sim.drape import simulate_drapes

    params, drapes = flat_pair
    ref = simulate_drapes(params, [3, 3], spacing=SPACING, measure_meshes=False, max_steps=20000).drapes
    for mine, theirs in zip(drapes, ref):
        assert mine.converged and theirs.converged and not mine.warm
        assert mine.steps == theirs.steps
        # on the CPU the compacted kernel is bit-identical to the reference (docs/simulator.md)
        np.testing.assert_allclose(mine.vertices, theirs.vertices, atol=1e-6)
        np.testing.assert_array_equal(mine.faces, theirs.faces)


def _measure(d):
    from scanner_io.meshio import SampleMeta, mesh_from_arrays
    from sim.fitting.capture import measure_at_levels

    return measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), check=False)


def test_a_drape_started_from_its_own_equilibrium_stays_there(flat_pair):
    from sim.fitting.simulate import drape_candidates

    params, (_, b) = flat_pair
    (again,), _ = drape_candidates([params[1]], [3], SPACING, warm_from=[b.positions])
    assert again.warm and again.converged and again.steps <= 400  # the two quiet checks of the solver
    np.testing.assert_allclose(again.vertices, b.vertices, atol=1e-4)


def test_warm_start_from_a_neighbour_reaches_the_flat_drop_in_fewer_steps():
    """c = 21 mm started from the c = 20 mm drape of the same seed. Where both lie in the same fold mode the
    warm start ends where the drop from flat ends; in another mode it keeps the mode it started in (the
    fit's first star therefore always drops from flat; docs/fitting.md, "Fit time")."""
    from sim.fitting.simulate import drape_candidates

    params = [ClothParams.from_bending_length(c, 0.2).validate() for c in (0.020, 0.021)]
    same_mode = 0
    for seed in (3, 4):
        (a, b), _ = drape_candidates(params, [seed, seed], SPACING, max_steps=20000)
        (warm,), _ = drape_candidates([params[1]], [seed], SPACING, max_steps=20000, warm_from=[a.positions])
        assert warm.converged and warm.steps < b.steps, (seed, warm.steps, b.steps)
        m_warm, m_flat = _measure(warm), _measure(b)
        if m_warm["nodes"] == m_flat["nodes"]:
            same_mode += 1
            assert m_warm["dc_percent"] == pytest.approx(m_flat["dc_percent"], abs=0.3)
    assert same_mode >= 1


def test_warm_start_of_the_wrong_shape_is_refused(flat_pair):
    from sim.fitting.simulate import drape_candidates

    params, (a, _) = flat_pair
    with pytest.raises(ValueError, match="warm start 0"):
        drape_candidates([params[0]], [3], SPACING, warm_from=[a.positions[:-1]])
