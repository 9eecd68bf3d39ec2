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


def test_a_compact_record_reruns_the_locked_family_like_the_full_one():
    """Synthetic captures (noise plus a locked 2nd harmonic along the response) through rerun_locked, full and
    compacted: the same p-values; the anisotropy is found; the isotropic and shaped p differ only in the null."""
    import math

    from sim.discovery.aniso_null import compact_record, rerun_locked

    rng = np.random.default_rng(3)
    z = (-0.01, -0.03, -0.05)
    t_ref = np.log([1.3, 2.0, 3.2])
    shape = np.array([1.0, 2.0, 3.0]) * 1e-3
    p2 = np.array([t / t_ref[0] * shape for t in t_ref], dtype=complex)
    d_ref = np.array([0.0015, 0.003, 0.006])
    o1 = np.array([d / 0.0015 * np.array([1.0, 1.5, 2.0]) * 1e-3 for d in d_ref], dtype=complex)
    o2 = 0.1 * o1
    caps = []
    for k in range(6):
        c2 = 0.8 * shape + (rng.normal(size=3) + 1j * rng.normal(size=3)) * 0.4e-3
        c1 = (rng.normal(size=3) + 1j * rng.normal(size=3)) * 0.3e-3
        levels = [{"z_m": zz, "a": [0.24, a1.real, a2.real, 0.001], "b": [0.0, -a1.imag, -a2.imag, 0.0]}
                  for zz, a1, a2 in zip(z, c1, c2)]
        caps.append({"name": f"c{k}", "levels": levels, "placement_offset_m": [0.0, 0.0]})
    rec = {"truth": {"cause": "bending_anisotropy"}, "captures": caps,
           "locked": {"aniso_t": t_ref, "aniso_p2": p2, "offset_d": d_ref, "offset_p1": o1, "offset_p2": o2,
                      "placements": rng.normal(size=6) * 1e-4 + 1j * rng.normal(size=6) * 1e-4, "groups": None,
                      "placement_c2": None}}
    full, small = rerun_locked(rec), rerun_locked(compact_record(rec))
    assert full["isotropic"]["p"] == pytest.approx(small["isotropic"]["p"])
    assert full["shaped"]["p"] == pytest.approx(small["shaped"]["p"])
    assert full["isotropic"]["significant"] and full["shaped"]["p"] < 0.005
    assert math.isclose(full["ratio"], small["ratio"])
