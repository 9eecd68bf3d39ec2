"""Fourier series of sections (Eq. 5-6): exact recovery, derivatives, uneven sampling, gaps, bad input."""

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.fourier import (FourierSeries, angular_weights, choose_order, fit_fourier, fit_fourier_many)


def random_series(rng, order, r0=0.12):
    a = np.concatenate([[2 * r0], rng.normal(0, 0.004, order)])
    b = np.concatenate([[0.0], rng.normal(0, 0.004, order)])
    return FourierSeries(a, b)


def test_noise_free_series_recovered_to_machine_precision_on_uneven_sampling():
    rng = np.random.default_rng(1)
    truth = random_series(rng, 12)
    phi = np.sort(rng.uniform(0, 2 * np.pi, 150))  # uneven, random spacing
    fit = fit_fourier(phi, truth(phi), 12, smoothing=0)
    assert np.max(np.abs(fit.a - truth.a)) < 1e-13
    assert np.max(np.abs(fit.b - truth.b)) < 1e-13
    assert fit.b[0] == 0.0 and fit.order == 12


def test_default_smoothing_is_negligible_on_a_covered_section():
    rng = np.random.default_rng(2)
    truth = random_series(rng, 10)
    phi = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    fit = fit_fourier(phi, truth(phi), 10)
    # harmonic i is damped by about 1e-8 * i^4 relative
    assert np.max(np.abs(fit.a - truth.a)) < 2e-4 * np.max(np.abs(truth.a[1:]))
    assert np.max(np.abs(fit.b - truth.b)) < 2e-4 * np.max(np.abs(truth.b[1:]))


def test_batch_fit_equals_single_fits():
    rng = np.random.default_rng(3)
    phi = np.sort(rng.uniform(0, 2 * np.pi, 300))
    curves = [random_series(rng, 8) for _ in range(3)]
    batch = fit_fourier_many(phi, np.vstack([c(phi) for c in curves]), 8)
    for c, f in zip(curves, batch):
        single = fit_fourier(phi, c(phi), 8)
        assert np.allclose(f.a, single.a, atol=1e-14) and np.allclose(f.b, single.b, atol=1e-14)


def test_derivatives_amplitude_phase_and_area():
    s = FourierSeries([0.24, 0.01, 0.0, 0.003], [0.0, 0.0, 0.02, 0.004])
    phi = np.linspace(0, 2 * np.pi, 400)
    exact_d1 = -0.01 * np.sin(phi) + 2 * 0.02 * np.cos(2 * phi) - 3 * 0.003 * np.sin(3 * phi) + 3 * 0.004 * np.cos(3 * phi)
    exact_d2 = (-0.01 * np.cos(phi) - 4 * 0.02 * np.sin(2 * phi) - 9 * 0.003 * np.cos(3 * phi)
                - 9 * 0.004 * np.sin(3 * phi))
    assert np.allclose(s(phi, 1), exact_d1, atol=1e-15)
    assert np.allclose(s(phi, 2), exact_d2, atol=1e-15)
    h = 1e-5
    assert np.allclose(s(phi, 3), (s(phi + h, 2) - s(phi - h, 2)) / (2 * h), atol=1e-7)
    amp, ph = s.amplitude(), s.phase()
    assert amp[0] == pytest.approx(0.12)
    assert np.allclose(amp[1:] * np.cos(ph[1:]), s.a[1:]) and np.allclose(amp[1:] * np.sin(ph[1:]), s.b[1:])
    dense = np.linspace(0, 2 * np.pi, 20001)[:-1]
    assert s.polar_area() == pytest.approx(0.5 * np.mean(s(dense) ** 2) * 2 * np.pi, rel=1e-12)


def test_angle_weighting_gives_the_orthogonal_projection_on_uneven_sampling():
    """A curve with more harmonics than the fit: with angle weights the fit approaches the true low
    harmonics (the L2 projection) although one half is sampled ten times denser; unweighted it does not."""
    rng = np.random.default_rng(4)
    truth = random_series(rng, 16)
    phi = np.concatenate([np.linspace(0, np.pi, 1000, endpoint=False), np.linspace(np.pi, 2 * np.pi, 100, endpoint=False)])
    weighted = fit_fourier(phi, truth(phi), 6, smoothing=0)
    plain = fit_fourier(phi, truth(phi), 6, weights=np.ones_like(phi), smoothing=0)
    target = truth.truncated(6)
    err_w = np.abs(np.concatenate([weighted.a - target.a, weighted.b - target.b])).max()
    err_p = np.abs(np.concatenate([plain.a - target.a, plain.b - target.b])).max()
    assert err_w < 3e-4
    assert err_p > 3 * err_w
    assert angular_weights(phi).sum() == pytest.approx(2 * np.pi)


def test_a_90_degree_gap_stays_bounded_with_regularisation():
    rng = np.random.default_rng(5)
    truth = FourierSeries([0.24, 0, 0, 0, 0, 0, 0.015], [0, 0, 0.004, 0, 0, 0, 0])  # six nodes
    phi = np.sort(rng.uniform(0, 2 * np.pi, 500))
    gap = (phi > 1.0) & (phi < 1.0 + np.pi / 2)
    phi = phi[~gap]
    r = truth(phi) + rng.normal(0, 2e-4, len(phi))
    inside = np.linspace(1.0, 1.0 + np.pi / 2, 200)
    covered = np.linspace(1.0 + np.pi / 2, 2 * np.pi + 1.0, 600)
    fit = fit_fourier(phi, r, 18)
    # bounded: within 10 mm of the measured range across the gap; exact (to the noise) elsewhere
    assert fit(inside).max() < r.max() + 0.010 and fit(inside).min() > r.min() - 0.010
    assert np.sqrt(np.mean((fit(covered) - truth(covered)) ** 2)) < 1e-4
    # without the penalty the same fit swings far outside the drape
    plain = fit_fourier(phi, r, 18, smoothing=0)
    assert np.abs(plain(inside) - truth(inside)).max() > 0.1


def test_order_rule():
    assert choose_order(8) == 24
    assert choose_order(1) == 6
    assert choose_order(20) == 40
    assert choose_order(8, n_points=31) == 15


@pytest.mark.parametrize("phi,r,order,message", [
    ([0.0, 1.0, np.nan], [0.1, 0.1, 0.1], 1, "NaN"),
    ([0.0, 1.0, 2.0], [0.1, 0.1, 0.1], 3, "cannot determine"),
    ([0.0, 1.0], [0.1], 1, "differ in length"),
    ([0.0, 1.0, 2.0], [0.1, 0.1, 0.1], -1, ">= 0"),
])
def test_bad_input(phi, r, order, message):
    with pytest.raises(InputError, match=message):
        fit_fourier(phi, r, order, smoothing=0)
