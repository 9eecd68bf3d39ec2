"""Catalogue and held-out selection on Fourier levels built from known response curves (no simulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.discovery.catalogue import CAUSES, VERDICTS, cause
from sim.discovery.select import anisotropy_model, offset_model, select
from sim.params import ClothParams

Z = (-0.005, -0.015, -0.025, -0.035, -0.045, -0.055)
T_REF = np.log([1.3, 2.0, 3.2])
D_REF = np.array([0.0015, 0.003, 0.006])
# response profiles that grow down the levels and saturate with magnitude, like the simulator's
PROFILE2 = np.array([0.1, 1.5, 2.5, 3.7, 4.9, 5.5]) * 1e-3
PROFILE1 = np.array([-0.2, -0.45, -0.6, -0.7, -0.6, -0.4])
P2 = np.array([PROFILE2 * (t / (1 + 0.3 * t)) for t in T_REF], dtype=complex)
P1 = np.array([PROFILE1 * d * (1 - 30 * d) for d in D_REF], dtype=complex)
Q2 = np.array([-0.1 * PROFILE2 * (d / 0.005) ** 2 for d in D_REF], dtype=complex)


def captures_from(c12: np.ndarray) -> list[dict]:
    """Capture dicts whose harmonics 1 and 2 are ``c12`` (M, L, 2); a node harmonic of random phase too."""
    rng = np.random.default_rng(0)
    caps = []
    for m, c in enumerate(c12):
        levels = []
        for z, (c1, c2) in zip(Z, c):
            node = 0.01 * np.exp(1j * rng.uniform(0, 2 * np.pi))
            a = [0.24, c1.real, c2.real, 0, 0, 0, 0, node.real]
            b = [0.0, -c1.imag, -c2.imag, 0, 0, 0, 0, -node.imag]
            levels.append({"z_m": z, "a": a, "b": b})
        caps.append({"name": f"c{m}", "levels": levels, "dc_percent": 50.0, "nodes": 7})
    return caps


def noisy(rng, m, signal: np.ndarray, sd=0.6e-3) -> np.ndarray:
    """m captures of a (L, 2) signal plus capture-to-capture noise that is correlated down the levels."""
    shape = (m, 1, 2)
    common = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) * sd
    own = (rng.normal(size=(m, len(Z), 2)) + 1j * rng.normal(size=(m, len(Z), 2))) * sd * 0.3
    return signal[None] + common * np.linspace(0.3, 1.0, len(Z))[None, :, None] + own


def models():
    return [anisotropy_model(T_REF, P2), offset_model(D_REF, P1, Q2)]



def test_catalogue_maps_every_cause_onto_cloth_params():
    base = ClothParams.from_bending_length(0.02)
    assert cause("bending_anisotropy").cloth_params(base, {"ratio": 2.5, "axis_deg": 30}).bending_ratio == 2.5
    p = cause("off_centre").cloth_params(base, {"dx_mm": 3.0, "dy_mm": -2.0})
    assert (p.offset_x, p.offset_y) == (0.003, -0.002)
    assert cause("bias_shear_softness").cloth_params(base, {"shear_ratio": 0.2}).shear_ratio == 0.2
    assert cause("nonlinear_bending").cloth_params(base, {"softening": 1.5}).softening == 1.5
    assert set(VERDICTS) == {"none", "bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending",
                             "unexplained"}
    with pytest.raises(InputError):
        cause("off_centre").cloth_params(base, {"dx_mm": 50.0, "dy_mm": 0.0})
    with pytest.raises(InputError):
        cause("bending_anisotropy").cloth_params(base, {"ratio": 2.0})
    with pytest.raises(InputError):
        cause("wrinkles")
    assert all(c.evaluated for c in CAUSES.values())  # every catalogue cause is a candidate


@pytest.mark.parametrize("ratio,axis", [(1.6, 20.0), (2.8, 135.0)])
def test_hidden_anisotropy_is_named_with_its_ratio_and_axis(ratio, axis):
    rng = np.random.default_rng(int(ratio * 10))
    model = anisotropy_model(T_REF, P2)
    v = math.log(ratio) * np.exp(-2j * math.radians(axis))
    sel = select(captures_from(noisy(rng, 8, model.predict({"v": v}))), models())
    assert sel.verdict["cause"] == "bending_anisotropy"
    assert sel.verdict["params"]["ratio"] == pytest.approx(ratio, rel=0.1)
    d = (sel.verdict["params"]["axis_deg"] - axis + 90) % 180 - 90
    assert abs(d) < 5
    assert sel.verdict["gain"] > 0.3
    assert sel.verdict["params_se"]["ratio"] > 0


def test_hidden_offset_is_named_with_its_offset():
    rng = np.random.default_rng(11)
    model = offset_model(D_REF, P1, Q2)
    w = complex(0.0025, -(-0.0015))  # dx = 2.5 mm, dy = -1.5 mm
    sel = select(captures_from(noisy(rng, 8, model.predict({"w": w}), sd=0.3e-3)), models())
    assert sel.verdict["cause"] == "off_centre"
    assert sel.verdict["params"]["dx_mm"] == pytest.approx(2.5, abs=0.5)
    assert sel.verdict["params"]["dy_mm"] == pytest.approx(-1.5, abs=0.5)


def test_no_cause_is_named_on_noise():
    named = 0
    for trial in range(20):
        rng = np.random.default_rng(100 + trial)
        sel = select(captures_from(noisy(rng, 6, np.zeros((len(Z), 2), dtype=complex))), models())
        named += sel.verdict["cause"] != "none"
        assert all(c["gain"] < 0.5 for c in sel.candidates)
    assert named <= 1


def test_a_repeatable_pattern_no_cause_predicts_is_unexplained():
    rng = np.random.default_rng(12)
    # a locked 2nd harmonic at the top levels only, where neither anisotropy nor offset moves it
    signal = np.zeros((len(Z), 2), dtype=complex)
    signal[:, 1] = np.array([3, 2.5, 0, 0, 0, 0]) * 1e-3 * np.exp(0.4j)
    sel = select(captures_from(noisy(rng, 8, signal, sd=0.3e-3)), models())
    assert sel.verdict["cause"] == "unexplained"
    assert sel.repeatable["significant"]


def test_selection_needs_three_captures():
    rng = np.random.default_rng(13)
    with pytest.raises(InputError):
        select(captures_from(noisy(rng, 2, np.zeros((len(Z), 2), dtype=complex))), models())


def test_an_offsets_own_second_harmonic_read_off_twins_is_not_taken_for_anisotropy():
    """A 5 mm offset whose drapes carry 5x the 2nd harmonic that the offset response predicts (the response's
    nodes lock differently from the captures' at a large offset): removing the response's c_2 leaves an
    anisotropy-like residual; removing what each capture's placement twin shows leaves none."""
    rng = np.random.default_rng(21)
    model = offset_model(D_REF, P1, Q2)
    m = 6
    w_true = 0.005 * np.exp(1j * math.radians(30))
    placements = w_true + (rng.normal(size=m) + 1j * rng.normal(size=m)) * 0.3e-3
    own = np.array([model.predict({"w": complex(p).conjugate()}) for p in placements])  # (M, L, 2)
    own[:, :, 1] *= 5.0
    c12 = noisy(rng, m, np.zeros((len(Z), 2), dtype=complex), sd=0.2e-3) + own
    twins_c2 = own[:, :, 1] + (rng.normal(size=own[:, :, 1].shape) + 1j * rng.normal(size=own[:, :, 1].shape)) * 0.1e-3
    caps = captures_from(c12)
    without = select(caps, models(), placements)
    aniso = next(c for c in without.candidates if c["cause"] == "bending_anisotropy")
    assert aniso["significant"]  # the failure this guards against
    with_twins = select(caps, models(), placements, placement_c2=twins_c2)
    assert with_twins.verdict["cause"] == "off_centre"
    assert not next(c for c in with_twins.candidates if c["cause"] == "bending_anisotropy")["significant"]


def test_captures_locked_the_same_way_as_isotropic_twins_are_not_anisotropy():
    """The lattice's own node arrangements give an isotropic drape a 2nd harmonic of ±A along one line; six
    captures that all lock the same way (here: +A, with a little noise) pass the F test, but their mean is no
    larger than the isotropic twins' own ±A, so anisotropy is not named. The same captures against twins whose
    modes are a third as large are an anisotropy of that size, and named."""
    from sim.discovery.select import ISO_MODE_FLOOR

    rng = np.random.default_rng(31)
    m = 6
    model = anisotropy_model(T_REF, P2)
    mode = model.predict({"v": math.log(1.3) * np.exp(-2j * math.radians(10.0))})  # (L, 2): the +A arrangement
    c12 = noisy(rng, m, mode, sd=0.1e-3)
    signs = np.array([1, -1, 1, -1, -1, 1])
    twins_big = signs[:, None] * mode[None, :, 1] + (rng.normal(size=(m, len(Z))) * 0.1e-3)
    placements = (rng.normal(size=m) + 1j * rng.normal(size=m)) * 0.3e-3
    caps = captures_from(c12)
    sel = select(caps, models(), placements=placements, placement_c2=twins_big)
    aniso = next(c for c in sel.candidates if c["cause"] == "bending_anisotropy")
    assert aniso["signature_p"] < 0.005 and aniso["gain_penalised"] >= 0.05  # the F test alone would name it
    assert aniso["isotropic_mode_ratio"] < ISO_MODE_FLOOR and not aniso["significant"]
    assert sel.verdict["cause"] != "bending_anisotropy"
    sel = select(caps, models(), placements=placements, placement_c2=twins_big / 3.0)
    aniso = next(c for c in sel.candidates if c["cause"] == "bending_anisotropy")
    assert aniso["isotropic_mode_ratio"] >= ISO_MODE_FLOOR and sel.verdict["cause"] == "bending_anisotropy"
