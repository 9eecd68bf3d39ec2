"""The shape-difference objectives (Eq. 9 and its rotation-aware variants) on synthetic Fourier levels."""

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.fitting.features import eq10_features, eq10_norm, evaluate_level
from sim.fitting.objective import (
    amplitude_difference,
    fourier_difference,
    rms_radial_error,
    rotate_levels,
    rotation_aligned_difference,
)


def random_levels(rng, n_levels=3, order=12, nodes=7):
    levels = []
    for k in range(n_levels):
        a = rng.normal(0, 2e-3, order + 1) / (1 + np.arange(order + 1))
        b = rng.normal(0, 2e-3, order + 1) / (1 + np.arange(order + 1))
        a[0] = 2 * (0.11 + 0.005 * k)
        a[nodes] += 0.01 * (k + 1)
        b[0] = 0.0
        levels.append({"z_m": -0.01 * (k + 1), "a": a.tolist(), "b": b.tolist()})
    return levels


def sampled_r(levels, phi):
    return np.stack([evaluate_level(level, phi) for level in levels])


def test_rotation_of_coefficients_rotates_the_curve():
    rng = np.random.default_rng(1)
    levels = random_levels(rng)
    theta = 0.7
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    rotated = rotate_levels(levels, theta)
    np.testing.assert_allclose(sampled_r(rotated, phi), sampled_r(levels, phi - theta), atol=1e-12)
    mirrored = rotate_levels(levels, 0.0, reflect=True)
    np.testing.assert_allclose(sampled_r(mirrored, phi), sampled_r(levels, -phi), atol=1e-12)


def test_identical_drapes_have_zero_difference():
    levels = random_levels(np.random.default_rng(2))
    assert fourier_difference(levels, levels) == 0.0
    assert amplitude_difference(levels, levels) == 0.0
    assert rotation_aligned_difference(levels, levels).difference < 1e-15
    assert rms_radial_error(levels, levels) == 0.0


@pytest.mark.parametrize("theta,reflect", [(0.3, False), (2.9, False), (4.0, True)])
def test_alignment_recovers_a_rigid_motion(theta, reflect):
    rng = np.random.default_rng(3)
    measured = random_levels(rng)
    simulated = rotate_levels(measured, -theta, reflect=False)
    if reflect:
        simulated = rotate_levels(simulated, 0.0, reflect=True)
    assert fourier_difference(measured, simulated) > 1e-5
    result = rotation_aligned_difference(measured, simulated, locked=())
    assert result.difference < 1e-10 * fourier_difference(measured, simulated)
    back = rotate_levels(simulated, result.rotation_rad, reflect=result.reflected)
    assert fourier_difference(measured, back) < 1e-12


def test_locked_harmonics_keep_their_phase():
    rng = np.random.default_rng(4)
    measured = random_levels(rng)
    for level in measured:
        level["a"][2] += 0.004  # a warp-locked second harmonic
    simulated = rotate_levels(measured, 0.5)
    free = rotation_aligned_difference(measured, simulated, locked=())
    locked = rotation_aligned_difference(measured, simulated, locked=(2,))
    assert free.difference < 1e-12
    # with the second harmonic locked its misalignment by 2*0.5 rad stays in the difference
    expected = sum(abs((m["a"][2] - 1j * m["b"][2]) * (1 - np.exp(-2j * 0.5))) ** 2 for m in measured)
    assert locked.difference >= expected * 0.999


def test_amplitude_difference_is_a_lower_bound_of_the_aligned_one():
    rng = np.random.default_rng(5)
    for _ in range(20):
        m, s = random_levels(rng), random_levels(rng)
        aligned = rotation_aligned_difference(m, s, locked=())
        assert amplitude_difference(m, s) <= aligned.difference + 1e-15
        assert aligned.difference <= fourier_difference(m, s) + 1e-15


def test_rms_radial_error_matches_sampling():
    rng = np.random.default_rng(6)
    m, s = random_levels(rng), random_levels(rng)
    phi = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    sampled = np.sqrt(np.mean((sampled_r(m, phi) - sampled_r(s, phi)) ** 2))
    assert rms_radial_error(m, s) == pytest.approx(sampled, rel=1e-9)


def test_mismatched_levels_are_rejected():
    levels = random_levels(np.random.default_rng(7))
    with pytest.raises(InputError, match="levels"):
        fourier_difference(levels, levels[:2])
    shifted = [{**level, "z_m": level["z_m"] - 0.005} for level in levels]
    with pytest.raises(InputError, match="height"):
        fourier_difference(levels, shifted)
    broken = [{**levels[0], "a": [float("nan")] * len(levels[0]["a"])}] + levels[1:]
    with pytest.raises(InputError, match="non-finite"):
        fourier_difference(broken, levels)


def test_eq10_prefers_the_matching_drape():
    rng = np.random.default_rng(8)
    target = random_levels(rng, nodes=7)
    features = eq10_features(7, target)
    r = evaluate_level(min(target, key=lambda l: l["z_m"]))
    assert features.r_max_m == pytest.approx(r.max()) and features.r_min_m == pytest.approx(r.min())
    stored = np.array([[7, features.r_max_m, features.r_min_m],
                       [8, features.r_max_m, features.r_min_m],
                       [7, features.r_max_m + 0.01, features.r_min_m],
                       [7, features.r_max_m, features.r_min_m - 0.01]])
    norm = eq10_norm(features, stored)
    assert np.argmin(norm) == 0
    assert norm[0] == pytest.approx(2.0)  # (0+1)^3 + (0+1)^2
    assert norm[1] == pytest.approx(7.0) and norm[2] == pytest.approx(9.0) and norm[3] == pytest.approx(5.0)


def test_expert_database_round_trip_and_lookups(tmp_path):
    from sim.fitting.expert_db import ExpertDatabase

    rng = np.random.default_rng(9)
    stored = []
    with ExpertDatabase(tmp_path / "expert.sqlite", create=True) as db:
        for i, nodes in enumerate([5, 6, 7, 8, 9]):
            levels = random_levels(rng, nodes=nodes)
            db.add({"bending_length_m": 0.01 + 0.005 * i}, seed=i,
                   measurement={"dc_percent": 30.0 + i, "nodes": nodes, "levels": levels})
            stored.append(levels)
        db.set_meta("levels_z_m", [l["z_m"] for l in stored[0]])
        assert len(db) == 5
    # reopen from the file, as a fresh process would
    with ExpertDatabase(tmp_path / "expert.sqlite") as db:
        rows = db.drapes()
        assert [r.nodes for r in rows] == [5, 6, 7, 8, 9]
        np.testing.assert_allclose(rows[2].levels[1]["a"], stored[2][1]["a"])
        assert db.meta()["levels_z_m"] == [l["z_m"] for l in stored[0]]
        # a rotated, mirrored copy of drape 3 is found by the rotation-invariant lookup
        query = rotate_levels(stored[3], 1.1, reflect=True)
        assert db.lookup_knn(query)[0].nodes == 8
        assert db.lookup_eq10(8, query)[0].nodes == 8


def test_expert_database_bad_files(tmp_path):
    from sim.fitting.expert_db import ExpertDatabase

    with pytest.raises(InputError, match="does not exist"):
        ExpertDatabase(tmp_path / "missing.sqlite")
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(InputError, match="not a readable"):
        ExpertDatabase(junk)
    with ExpertDatabase(tmp_path / "empty.sqlite", create=True) as db:
        with pytest.raises(InputError, match="no converged"):
            db.lookup_eq10(7, random_levels(np.random.default_rng(0)))
