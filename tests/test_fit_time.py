"""The fit's time savings (docs/fitting.md, "Fit time", session 8): a flat drop already made is taken from the
earlier drape (bit for bit what a re-simulation gives), the fine stage's gain rule compares the predicted gain of
the vertex with its standard error over captures, and the fit JSON's timing adds up."""

import numpy as np
import pytest

from scanner_io.meshio import SampleMeta, mesh_from_arrays
from sim.fitting.capture import measure_at_levels
from sim.fitting.fit import Evaluation, Evaluator, FitOptions, predicted_gain

SPACING = 0.015  # coarse: a drape takes a fraction of a second


def _star_evaluations(per_capture_of_u, h, x0=0.0):
    """Evaluations of a 1-D star (centre, -h, +h in log c) whose per-capture objective is per_capture_of_u(u)."""
    out = []
    for u in (0.0, -1.0, 1.0):
        d = np.asarray(per_capture_of_u(u), dtype=float)[:, None]
        out.append(Evaluation(x=np.array([x0 + u * h, 0.0]), seeds=[0], sims=[None], d=d, converged=[True]))
    return out


def test_predicted_gain_is_the_per_capture_parabolas_gain_at_the_vertex():
    h = np.array([0.08, 0.25])
    rng = np.random.default_rng(1)
    offsets = rng.random(12)
    # every capture a parabola of minimum at u = 0.4: the vertex gains (1 - 0.4)^2 - 0.4^2... over the best point
    star = _star_evaluations(lambda u: (u - 0.4) ** 2 + offsets, h[0])
    gain, se = predicted_gain(star, h, [0], np.array([0.4 * h[0], 0.0]))
    best = min((u - 0.4) ** 2 for u in (0.0, -1.0, 1.0))  # the centre, 0.16
    assert gain == pytest.approx(best) and se == pytest.approx(0.0, abs=1e-12)
    # captures that disagree on where the minimum lies: the same mean gain, now with a spread
    shift = rng.normal(0.0, 0.5, 12)
    shift -= shift.mean()
    noisy = _star_evaluations(lambda u: (u - 0.4 - shift) ** 2 + offsets, h[0])
    gain2, se2 = predicted_gain(noisy, h, [0], np.array([0.4 * h[0], 0.0]))
    # each capture's parabola at u = 0.4 against its value at the centre: mean of (0.4+s)^2 - s^2 = 0.16
    assert gain2 == pytest.approx(0.16) and se2 > 0.05
    # a vertex that is itself the best point gains nothing
    assert predicted_gain(star, h, [0], star[0].x)[0] == pytest.approx(0.0, abs=1e-12)


@pytest.fixture(scope="module")
def captures():
    from sim.drape import simulate_drapes
    from sim.params import ClothParams

    batch = simulate_drapes([ClothParams.from_bending_length(0.022, 0.2)] * 2, [601, 602], spacing=SPACING,
                            measure_meshes=False)
    return [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), check=False, name=f"s{d.seed}")
            for d in batch.drapes]


def _evaluator(caps, reuse: bool):
    opts = FitOptions(spacing=SPACING, progress=False, reuse_flat_drops=reuse)
    return Evaluator(caps, [l["z_m"] for l in caps[0]["levels"]], SampleMeta(), opts)


def test_a_verification_at_a_star_point_takes_the_stars_flat_drops(captures):
    x = np.array([np.log(0.020), 0.0])
    ev = _evaluator(captures, reuse=True)
    ev.evaluate([x], [0, 1])
    (verified,) = ev.evaluate([x], [0, 1, 2], kind="verification")
    assert ev.simulations == 3 and ev.batches[-1]["reused_flat_drops"] == 2 and ev.batches[-1]["drapes"] == 1
    # re-simulating instead gives the same drapes, bit for bit: each cloth of a launch is independent
    ref_ev = _evaluator(captures, reuse=False)
    (ref,) = ref_ev.evaluate([x], [0, 1, 2], kind="verification")
    assert ref_ev.simulations == 3 and ref_ev.batches[-1]["reused_flat_drops"] == 0
    for mine, theirs in zip(verified.sims, ref.sims):
        assert mine == theirs
    np.testing.assert_array_equal(verified.d, ref.d)
    assert verified.j == ref.j
    # a warm-started launch is never taken from the flat drops
    ev.evaluate([x], [0, 1], warm=True)
    assert ev.batches[-1]["reused_flat_drops"] == 0 and ev.batches[-1]["warm_started"] == 2
    # the timing record adds up: every drape of the evaluator is in one launch record
    assert sum(b["drapes"] for b in ev.batches) == ev.simulations
    assert sum(b["solver_steps"] for b in ev.batches) == ev.steps
    assert all(b["solve_cpu_s"] >= 0 and b["measure_cpu_s"] >= 0 for b in ev.batches)


def test_gain_rule_stops_only_where_the_gain_is_within_its_noise():
    from sim.fitting.fit import gain_stop

    h = np.array([0.08, 0.25])
    rng = np.random.default_rng(2)
    offsets = rng.random(24)
    shift = rng.normal(0.0, 0.5, 24)
    shift -= shift.mean()
    vertex = np.array([0.4 * h[0], 0.0])
    # captures that agree: the vertex's gain (0.16) is many SE: go on
    sharp = _star_evaluations(lambda u: (u - 0.4) ** 2 + 1e-3 * rng.standard_normal(24) + offsets, h[0])
    assert gain_stop(sharp, h, [0], vertex, 2.0, 3) is None
    # captures whose optima scatter widely about the vertex: the same gain within 2 SE: stop, with the figures
    noisy = _star_evaluations(lambda u: (u - 0.4 - 8 * shift) ** 2 + offsets, h[0])
    stop = gain_stop(noisy, h, [0], vertex, 2.0, 3)
    assert stop is not None and stop["predicted_gain_m2"] < 2.0 * stop["gain_se_m2"]
    # switched off, or too few evaluations for the uncertainty's quadratic (a 2-D star of 5 points): go on
    assert gain_stop(noisy, h, [0], vertex, 0.0, 3) is None
    assert gain_stop(noisy, h, [0, 1], vertex, 2.0, 5) is None
