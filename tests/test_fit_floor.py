"""The rms radial error of the fit's quality and its repeatability floor (sim.fitting.floor), checked against
brute force: sampled curves R(phi) and every rotation on a fine grid."""

import itertools

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.fitting.features import evaluate_level
from sim.fitting.fit import mean_shape_rms
from sim.fitting.floor import expected_best_of_k, mean_levels, repeatability_floor, total_rms
from sim.fitting.objective import aligned_level_rms, rotate_levels
from test_fit_objective import random_levels

PHI = np.linspace(0, 2 * np.pi, 720, endpoint=False)
N_BRUTE = 3600  # 0.1 degree rotations


def sampled_level_rms(measured, simulated):
    return np.array([np.sqrt(np.mean((evaluate_level(m, PHI) - evaluate_level(s, PHI)) ** 2))
                     for m, s in zip(measured, simulated)])


def _split(levels, locked):
    """(locked part, free part) of the levels as coefficient lists."""
    def keep(level, mask):
        a, b = np.asarray(level["a"], float), np.asarray(level["b"], float)
        return {**level, "a": np.where(mask, a, 0.0).tolist(), "b": np.where(mask, b, 0.0).tolist()}

    k = np.arange(len(levels[0]["a"]))
    fixed = np.isin(k, [0, *locked])
    return [keep(l, fixed) for l in levels], [keep(l, ~fixed) for l in levels]


def brute_force_rms(measured, simulated, locked=(1, 2)):
    """Smallest sampled rms over 0.1 degree rotations and both reflections of the simulated node pattern:
    the free part of R(phi) is sampled on the rotation grid, where a rotation is a shift of the samples."""
    phi = np.linspace(0, 2 * np.pi, N_BRUTE, endpoint=False)
    fixed, free = _split(simulated, locked)
    target = np.stack([evaluate_level(m, phi) - evaluate_level(f, phi) for m, f in zip(measured, fixed)])
    best = np.inf
    for reflect in (False, True):
        pattern = np.stack([evaluate_level(f, -phi if reflect else phi) for f in free])
        # mean((target - roll(pattern, s))^2) for every shift s at once: the shifted cross term is the circular
        # cross-correlation sum_n target[n] pattern[n - s] (by FFT, exact to round-off; a loop over the 3600
        # rolls gives the same minimum but took most of this file's runtime)
        cross = np.fft.irfft(np.fft.rfft(target, axis=1) * np.conj(np.fft.rfft(pattern, axis=1)), n=N_BRUTE,
                             axis=1).sum(axis=0)
        mse = (np.sum(target ** 2) + np.sum(pattern ** 2) - 2 * cross) / target.size
        best = min(best, float(mse.min()))
    return float(np.sqrt(best))


def test_aligned_level_rms_is_the_best_motion_of_the_node_pattern():
    rng = np.random.default_rng(0)
    measured = [random_levels(rng, nodes=7) for _ in range(2)]
    simulated = [random_levels(rng, nodes=7), random_levels(rng, nodes=8)]
    per_level, theta, reflected = aligned_level_rms(measured, simulated, return_motion=True)
    assert per_level.shape == (2, 2, 3)
    for i, j in itertools.product(range(2), range(2)):
        # the motion it returns reproduces its per-level figures on sampled curves ...
        moved = rotate_levels(simulated[j], theta[i, j], bool(reflected[i, j]), locked=(1, 2))
        np.testing.assert_allclose(per_level[i, j], sampled_level_rms(measured[i], moved), rtol=1e-6)
        # ... and no rotation or reflection on the 0.1 degree grid does better (the grid's own best lies up to
        # 0.05 degree off the optimum, so it may be slightly worse)
        brute = brute_force_rms(measured[i], simulated[j])
        assert brute * (1 - 2e-3) <= total_rms(per_level[i, j]) <= brute * (1 + 1e-9)


def test_locked_harmonics_are_neither_rotated_nor_mirrored():
    rng = np.random.default_rng(1)
    levels = random_levels(rng)
    moved = rotate_levels(levels, 1.1, reflect=True, locked=(1, 2))
    for a, b in zip(levels, moved):
        np.testing.assert_allclose(a["a"][:3], b["a"][:3])
        np.testing.assert_allclose(a["b"][:3], b["b"][:3])
    # the node pattern moved, and the alignment undoes it exactly
    assert total_rms(sampled_level_rms(levels, moved)) > 1e-3
    assert total_rms(aligned_level_rms([levels], [moved])[0, 0]) < 1e-7  # 0.1 µm: the refined rotation search


def test_expected_best_of_k_matches_enumeration():
    d = np.array([5.0, 1.0, 3.0, 8.0, 2.0, 7.0])
    for k in (1, 2, 4, 6):
        exact = np.mean([min(c) for c in itertools.combinations(d, k)])
        assert expected_best_of_k(d, k) == pytest.approx(exact, rel=1e-12)
    with pytest.raises(InputError):
        expected_best_of_k(d, 7)


def test_floor_of_rotated_copies_is_zero_and_of_noisy_copies_is_not():
    rng = np.random.default_rng(2)
    base = random_levels(rng, nodes=8)
    copies = [{"levels": rotate_levels(base, t, locked=(1, 2))} for t in rng.uniform(0, 2 * np.pi, 6)]
    floor = repeatability_floor(copies, k_best=2)
    assert floor["pair_mm"] < 1e-3 and floor["best_of_k_mm"] < 1e-3  # mm
    # the mean of randomly turned node patterns smears the nodes: far from any one capture
    assert floor["vs_mean_mm"] > 1.0
    noisy = [{"levels": random_levels(rng, nodes=8)} for _ in range(6)]
    f = repeatability_floor(noisy, specimens=[0, 0, 1, 1, 2, 2], k_best=3)
    assert 0 < f["best_of_k_mm"] <= f["pair_mm"]
    assert {"pair_same_specimen_mm", "pair_other_specimen_mm"} <= set(f)
    with pytest.raises(InputError, match="at least"):
        repeatability_floor(noisy[:3], k_best=4)


def test_mean_shape_rms_ignores_the_node_pattern():
    rng = np.random.default_rng(3)
    drapes = [random_levels(rng) for _ in range(4)]
    turned = [rotate_levels(d, t, locked=(1, 2)) for d, t in zip(drapes, (0.4, 1.3, 2.2, 5.0))]
    assert mean_shape_rms(drapes, turned) < 1e-12
    wider = [[{**l, "a": [l["a"][0] + 0.004, *l["a"][1:]]} for l in d] for d in drapes]  # mean radius + 2 mm
    assert mean_shape_rms(drapes, wider) == pytest.approx(0.002, rel=1e-9)


def test_floor_on_real_captures_matches_sampled_curves(shared_data):
    from sim.fitting.capture import FIT_LEVELS_Z_M
    from workbench.commands.fit import load_captures

    captures, _ = load_captures(shared_data / "cusick_bdp" / "fabric_03.npz", FIT_LEVELS_Z_M, 5, progress=False)
    floor = repeatability_floor(captures, k_best=2)
    levels = [c["levels"] for c in captures]
    matrix = total_rms(aligned_level_rms(levels[:2], levels))
    for i, j in ((0, 1), (0, 4), (1, 0), (1, 3)):
        brute = brute_force_rms(levels[i], levels[j])
        assert brute * (1 - 2e-3) <= matrix[i, j] <= brute * (1 + 1e-9)
    assert floor["pair_mm"] > 0 and floor["vs_mean_mm"] > 0
    mean = mean_levels(levels)
    assert len(mean) == len(FIT_LEVELS_Z_M)
