"""The anisotropy test's null diagnostics (sim.discovery.aniso_null): scatter shape, binomial interval, summary."""

from __future__ import annotations

import numpy as np
import pytest

from sim.discovery.aniso_null import binomial_ci, noncircularity, noncircularity_p, null_summary


def test_noncircularity_is_one_on_a_line_and_zero_for_a_symmetric_cross():
    line = np.array([-2, -1, 0, 1, 2, 3], dtype=float) * np.exp(0.7j)
    assert noncircularity(line) == pytest.approx(1.0)
    cross = np.array([1, -1, 1j, -1j, 2, -2, 2j, -2j], dtype=complex)
    assert noncircularity(cross) == pytest.approx(0.0, abs=1e-12)
    # a line-shaped sample is rare for circular scatter, a cross is not
    assert noncircularity_p(line, 4000) < 0.01 < noncircularity_p(cross, 4000)


def test_binomial_interval_is_clopper_pearson():
    lo, hi = binomial_ci(0, 23)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 23))  # exact for k = 0
    lo, hi = binomial_ci(2, 96)
    assert 0.002 < lo < 0.003 and 0.07 < hi < 0.075


def test_null_summary_counts_false_alarms_below_alpha():
    ps = [0.001, 0.004, 0.2, 0.6, 0.9, 0.03]
    s = null_summary(ps, 0.005)
    assert s["false_alarms"] == 2 and s["n"] == 6
    assert s["below"]["0.05"] == 3 and s["below"]["0.5"] == 4
    assert 0 < s["ks_uniform_p"] <= 1
