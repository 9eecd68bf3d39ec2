"""Round trip on our own simulations: drape a fabric whose parameters are not in the database, measure it
like a real capture (other seeds than the fit's), fit it. Goals of issue 4: bending length within 3 %,
warp/weft ratio within 10 %. Coarse grids (12 and 10 mm) so that CI can afford it; the benchmark repeats it at
the database's resolution (workbench bench fit)."""

import numpy as np
import pytest

from scanner_io.meshio import SampleMeta, mesh_from_arrays
from sim.fitting.capture import measure_at_levels
from sim.fitting.fit import FitOptions, fit_captures
from sim.fitting.start import ParamSet

SPACING = 0.012
# The orthotropic round trip's grid, 10 mm (c/h = 2.3): there the cell/angle model drapes the truth (c = 2.3 cm,
# ratio 2) into one 6-node state for every seed at every warp direction 0-75 deg, its second harmonic exactly along
# the warp, and the objective's ratio profile has its minimum at 2.0 for every fit seed. On the 12 mm grid
# (c/h = 1.9) the same truth settles into 5-, 6- or 8-node states by seed (DC 61.3-64.4), so four captures do not
# make its anisotropy significant for the auto test (t = 7.8 against 10.2), and the ratio profile is rough (J
# jumps 2-4x between neighbouring ratios as the fit's seeds switch states; argmin 2.0/2.4/2.0). Before the
# clamp's twist weights were made rotation-invariant (sim.builder.twist_weights) every seed there fell into one
# chiral state with its second harmonic 7.6 deg off the warp, which the fit took for the warp (fits ended at
# ratio 2.6, the start). Profiles: benchmarks/fit_ratio_profile.py, benchmarks/results/adopt8o_ratio_profile*.json
# (docs/fitting.md, "The orthotropic round trip under the cell/angle default").
ORTHO_SPACING = 0.010


def same_grid(spacing: float) -> dict:
    """Fit options that search the truth's own grid. The truth here is a coarse grid's own drape (c/h = 1.8-2.3),
    so the resolution rule, which would hand the final rounds of a c < 2 h fit to a finer grid (another
    discretisation than the truth's), is off. Its own round trip (truth on the fine grid):
    tests/test_fit_resolution.py."""
    return dict(spacing=spacing, progress=False, refine_below_c_over_h=0)


def _drapes(params_list, seeds, spacing=SPACING):
    from sim.drape import simulate_drapes

    batch = simulate_drapes(params_list, seeds, spacing=spacing, measure_meshes=False)
    return [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), check=False, name=f"s{d.seed}")
            for d in batch.drapes]


def _database(spacing):
    """A small database on a grid of parameters that does not contain the test fabrics."""
    from sim.params import ClothParams

    grid = [(c, r) for c in (0.014, 0.019, 0.026) for r in (1.0, 2.6)]
    params = [ClothParams.from_bending_length(c, 0.2, bending_ratio=r) for c, r in grid]
    caps = _drapes(params, [11] * len(params), spacing)
    sets = []
    for (c, r), cap in zip(grid, caps):
        sets.append(ParamSet(params={"bending_length_m": c, "bending_ratio": r}, levels=[cap["levels"]],
                             nodes=[cap["nodes"]], dc=[cap["dc_percent"]],
                             features=[np.array([cap["nodes"], 0.0, 0.0])]))
    return sets


@pytest.fixture(scope="module")
def coarse_sets():
    return _database(SPACING)


@pytest.fixture(scope="module")
def ortho_sets():
    return _database(ORTHO_SPACING)


@pytest.mark.slow
def test_round_trip_isotropic(coarse_sets):
    from sim.params import ClothParams

    truth = 0.0213
    caps = _drapes([ClothParams.from_bending_length(truth, 0.2)] * 3, [501, 502, 503])
    # model given: on this coarse 12 mm grid an isotropic drape shows a 2 mm grid-locked second harmonic
    # (below 0.9 mm at the database's 6 mm), which the auto test would take for anisotropy
    fit = fit_captures(caps, SampleMeta(), coarse_sets, FitOptions(**same_grid(SPACING)),
                       model="isotropic")
    assert fit["params"]["bending_length_m"] == pytest.approx(truth, rel=0.03)
    assert fit["simulations"] <= 20
    unc = fit["uncertainty"]["bending_length_m"]
    assert unc["standard_error"] < 0.03 * truth


@pytest.mark.slow
def test_round_trip_orthotropic_with_unknown_axis(ortho_sets):
    from sim.params import ClothParams

    c, r, axis = 0.023, 2.0, 30.0
    caps = _drapes([ClothParams.from_bending_length(c, 0.2, bending_ratio=r, bending_axis_deg=axis)] * 4,
                   [601, 602, 603, 604], ORTHO_SPACING)
    # three fits with different simulation seeds, judged by their median: a single seed's pass or fail can be luck
    # (the springs/chord model on the 12 mm grid, before the twist-weight fix, scattered the ratio by +-10-20 % from
    # seed to seed); the cell/angle model at 10 mm gave c +0.21 %, ratio +1.6-1.7 %, axis 30.0 deg for fit seeds
    # 0-2 alike; the tolerances are the issue's
    fits = [fit_captures(caps, SampleMeta(), ortho_sets, FitOptions(**same_grid(ORTHO_SPACING), seed=seed),
                         model="auto") for seed in (0, 1, 2)]
    assert all(f["model"] == "orthotropic" for f in fits)
    ps = [f["params"] for f in fits]
    assert np.median([p["bending_length_m"] for p in ps]) == pytest.approx(c, rel=0.03)
    assert np.median([p["bending_ratio"] for p in ps]) == pytest.approx(r, rel=0.10)
    for p in ps:
        assert abs((p["bending_axis_deg"] - axis + 90) % 180 - 90) < 10
