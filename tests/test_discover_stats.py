"""Residuals and phase-locking statistics on synthetic Fourier levels whose answer is known analytically."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.discovery.repeatability import hotelling_mean_test, locking_table, rayleigh_test
from sim.discovery.residuals import harmonic_stack, peak_angle, residual_spectrum, to_material_frame
from sim.fitting.objective import level_coefficients, rotate_levels

Z = (-0.01, -0.03, -0.05)
ORDER = 10


def capture(c: np.ndarray, mean_radius=0.12, name="c") -> dict:
    """A capture dict with levels whose complex harmonics are ``c`` (L, n): a_k = Re c_k, b_k = -Im c_k."""
    levels = []
    for z, row in zip(Z, c):
        a = [2 * mean_radius] + list(np.real(row))
        b = [0.0] + list(-np.imag(row))
        levels.append({"z_m": z, "a": a, "b": b})
    return {"name": name, "levels": levels, "dc_percent": 40.0, "nodes": 7}


def drapes(rng, m, c2=0.0, c1=0.0, node_amp=0.01, nodes=7):
    """m captures: fixed (complex) c1, c2 on every level plus a node harmonic at a random phase per capture,
    and 0.3 mm of white coefficient noise."""
    out = []
    for j in range(m):
        c = (rng.normal(size=(len(Z), ORDER)) + 1j * rng.normal(size=(len(Z), ORDER))) * 3e-4
        c[:, 0] += c1
        c[:, 1] += c2
        c[:, nodes - 1] += node_amp * np.exp(1j * rng.uniform(0, 2 * np.pi))
        out.append(capture(c, name=f"cap{j}"))
    return out


def test_rayleigh_p_is_calibrated_under_uniform_angles():
    rng = np.random.default_rng(1)
    p = np.array([rayleigh_test(rng.uniform(0, 2 * np.pi, 12))[1] for _ in range(3000)])
    assert 0.035 < np.mean(p < 0.05) < 0.065
    assert 0.004 < np.mean(p < 0.01) < 0.02


@pytest.mark.parametrize("n", [4, 6])
def test_rayleigh_p_is_calibrated_for_few_captures(n):
    rng = np.random.default_rng(10 + n)
    p = np.array([rayleigh_test(rng.uniform(0, 2 * np.pi, n))[1] for _ in range(2000)])
    assert 0.035 < np.mean(p < 0.05) < 0.065
    assert rayleigh_test(np.full(n, 0.3) + rng.normal(0, 0.05, n))[1] < 1e-3


def test_rayleigh_detects_concentrated_angles():
    rng = np.random.default_rng(2)
    rbar, p = rayleigh_test(rng.vonmises(1.0, 4.0, 12))
    assert rbar > 0.7 and p < 1e-3


def test_hotelling_p_is_calibrated_and_detects_a_mean():
    rng = np.random.default_rng(3)
    noise = lambda n: rng.normal(size=n) + 1j * rng.normal(size=n) * 0.5  # anisotropic scatter
    p = np.array([hotelling_mean_test(noise(8))[1] for _ in range(3000)])
    assert 0.035 < np.mean(p < 0.05) < 0.065
    assert hotelling_mean_test(noise(8) + 2.0 * np.exp(0.7j))[1] < 1e-3


def test_tests_refuse_too_few_captures():
    with pytest.raises(InputError):
        rayleigh_test([0.1])
    with pytest.raises(InputError):
        hotelling_mean_test([1 + 1j, 2 + 0j])


def test_material_frame_matches_rigid_rotation_of_the_levels():
    rng = np.random.default_rng(4)
    cap = drapes(rng, 1, c2=0.004)[0]
    warp = math.radians(35.0)
    rotated = rotate_levels(cap["levels"], -warp)
    _, c_rot = level_coefficients(rotated, ORDER)
    _, c = level_coefficients(cap["levels"], ORDER)
    np.testing.assert_allclose(to_material_frame(c, warp), c_rot, atol=1e-12)


def test_peak_angle_is_where_the_harmonic_peaks():
    phi = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    for k, c in ((1, 0.003 * np.exp(-1j * 0.4)), (2, 0.002 * np.exp(-2j * 1.1)), (3, 1e-3 * np.exp(0.3j))):
        r = np.real(c * np.exp(1j * k * phi))
        assert abs(np.exp(1j * k * phi[np.argmax(r)]) - np.exp(1j * k * peak_angle(c, k))) < 1e-2


def test_second_harmonic_locked_to_the_material_axis_is_found_with_its_direction():
    rng = np.random.default_rng(5)
    true_axis, declared = math.radians(50.0), 20.0
    caps = drapes(rng, 12, c2=0.002 * np.exp(-2j * true_axis))
    table = locking_table(caps, warp_angle_deg=declared, harmonics=(1, 2, 3, 7))
    assert table["2"]["locked"]
    assert table["2"]["mean_direction_deg"] == pytest.approx(30.0, abs=5.0)  # relative to the declared warp
    assert table["2"]["mean_amplitude_m"] == pytest.approx(3 * 0.002, rel=0.15)  # three levels summed
    assert not table["7"]["locked"]  # the nodes wander: large amplitude, random phase
    assert table["7"]["rms_amplitude_m"] > 5 * table["2"]["mean_amplitude_m"] / 3
    assert not table["1"]["locked"] and not table["3"]["locked"]


def test_first_harmonic_locked_to_the_pedestal_frame_gives_the_offset_direction():
    rng = np.random.default_rng(6)
    caps = drapes(rng, 8, c1=0.003 * np.exp(-1j * math.radians(200.0)))
    t = locking_table(caps, warp_angle_deg=70.0, harmonics=(1, 2))
    assert t["1"]["locked"] and t["1"]["mean_direction_deg"] == pytest.approx(200.0, abs=5.0)
    assert not t["2"]["locked"]


def test_no_locked_pattern_in_pure_node_noise():
    rng = np.random.default_rng(7)
    false = 0
    for trial in range(40):
        t = locking_table(drapes(rng, 6), harmonics=(1, 2, 3, 4))
        false += sum(t[k]["locked"] for k in t)
    assert false <= 4  # 160 tests at alpha = 0.01 (both tests): about 1 expected


def test_residual_spectrum_recovers_known_differences():
    rng = np.random.default_rng(8)
    axis = math.radians(15.0)
    measured = drapes(rng, 10, c2=0.003 * np.exp(-2j * axis), node_amp=0.012)
    simulated = drapes(rng, 10, node_amp=0.008)
    spec = residual_spectrum(measured, simulated, warp_angle_deg=0.0, order=ORDER)
    k2 = [r for r in spec["rows"] if r.harmonic == 2]
    for r in k2:
        assert r.locked and r.residual_m == pytest.approx(0.003, abs=4e-4)
        assert math.degrees(r.phase_rad) == pytest.approx(15.0, abs=8.0)
    k7 = [r for r in spec["rows"] if r.harmonic == 7]
    for r in k7:
        assert not r.locked and r.residual_m == pytest.approx(0.004, abs=6e-4)
    np.testing.assert_allclose(spec["mean_radius_residual_m"], 0.0, atol=1e-12)


def test_residual_spectrum_refuses_mismatched_levels():
    rng = np.random.default_rng(9)
    a, b = drapes(rng, 3), drapes(rng, 3)
    for cap in b:
        cap["levels"] = cap["levels"][:2]
    with pytest.raises(InputError):
        residual_spectrum(a, b)
    with pytest.raises(InputError):
        harmonic_stack([])


def test_confusion_design_covers_every_stratum():
    from sim.discovery.confusion import EVALUATED_CAUSES, design

    n = len(EVALUATED_CAUSES)
    assert set(EVALUATED_CAUSES) == {"none", "bending_anisotropy", "off_centre", "bias_shear_softness",
                                     "nonlinear_bending"}
    strata = {(d["cause"], d["magnitude_bin"], d["stiffness_bin"]) for d in map(design, range(4 * n))}
    assert len(strata) == 4 * n and {s[0] for s in strata} == set(EVALUATED_CAUSES)
    soft, stiff = design(0)["bending_length_range_m"], design(2 * n)["bending_length_range_m"]
    assert soft[1] <= stiff[0]


def _elongated(rng, n, m, kappa, mean=0.0):
    """n samples of m complex values, Gaussian scatter with principal variances 1 +- kappa at a random
    orientation (the same within a sample), around ``mean``."""
    z = rng.normal(size=(n, m)) * math.sqrt(1 + kappa) + 1j * rng.normal(size=(n, m)) * math.sqrt(1 - kappa)
    return z * np.exp(1j * rng.uniform(0, math.pi, size=(n, 1))) + mean


def test_shaped_mean_test_holds_its_size_where_the_isotropic_test_does_not():
    """Scatter along a line (noncircularity 0.95, what stiff drapes' node-locked 2nd harmonic gives): the
    isotropic F test rejects ~2.3 % at a nominal 0.5 %; the p-value taken under the sample's own shape stays
    near its level, and for isotropic scatter it is not too liberal either."""
    from sim.discovery.repeatability import isotropic_mean_test, shaped_mean_test

    rng = np.random.default_rng(5)
    alpha = 0.005
    for kappa, n, iso_at_least in ((0.95, 2000, 0.015), (0.0, 1000, None)):
        z = _elongated(rng, n, 6, kappa)
        p_iso = np.array([isotropic_mean_test(x)[1] for x in z])
        p_shaped = np.array([shaped_mean_test(x, n_draws=4000, seed=k)[1] for k, x in enumerate(z)])
        if iso_at_least is not None:
            assert np.mean(p_iso < alpha) > iso_at_least  # the miscalibration this test exists for
        assert np.mean(p_shaped < alpha) < 0.0115  # binomial sd at 0.007 and n 2000: 0.0019


def test_shaped_mean_test_keeps_more_power_than_hotelling():
    from sim.discovery.repeatability import hotelling_mean_test, shaped_mean_test

    rng = np.random.default_rng(6)
    z = _elongated(rng, 600, 6, 0.0, mean=2.0)
    p_shaped = np.array([shaped_mean_test(x, n_draws=4000)[1] for x in z])
    p_hot = np.array([hotelling_mean_test(x)[1] for x in z])
    assert np.mean(p_shaped < 0.005) > 0.45  # measured 0.55 by a larger Monte Carlo
    assert np.mean(p_shaped < 0.005) > 1.5 * np.mean(p_hot < 0.005)  # Hotelling: 0.26


def test_shaped_mean_test_statistic_is_the_isotropic_one_and_reproducible():
    from sim.discovery.repeatability import isotropic_mean_test, shaped_mean_test

    z = np.array([1 + 0.1j, 0.8 - 0.2j, 1.3 + 0.05j, 0.9 + 0.3j, 1.1 - 0.1j, 0.7 + 0.0j])
    f, p, kappa = shaped_mean_test(z)
    assert f == pytest.approx(isotropic_mean_test(z)[0])
    assert shaped_mean_test(z)[1] == p and 0 <= kappa <= 1
    with pytest.raises(InputError):
        shaped_mean_test(z[:2])
