"""The profile causes (nonlinear bending, bias shear softness): joint fit with the bending length, held out,
on capture dicts built from known profile curves (no simulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.discovery.profile import ProfileCurves, fit_profile, profile_candidates, profile_features
from sim.discovery.select import ALPHA, MIN_GAIN, folds

Z = (-0.005, -0.015, -0.025, -0.035, -0.045, -0.055)
L = len(Z)
LN_C = np.log([0.021, 0.026, 0.032])
# isotropic profile (the simulator's at c = 26 mm): the mean radius per level and its change per unit ln c
RADIUS = np.array([96.4, 109.3, 119.7, 127.2, 131.9, 133.4]) * 1e-3
D_RADIUS_DG = np.array([16.8, 36.7, 42.9, 34.0, 21.5, 18.2]) * 1e-3
# cause changes (the simulator's at c = 26 mm: softening 1.6, shear_ratio 0.1; docs/discovery.md)
SOFT_CHANGE = np.array([-2.9, -7.6, -11.1, -11.3, -10.2, -8.8]) * 1e-3
SHEAR_CHANGE = np.array([-1.6, -2.9, -4.2, -4.3, -4.9, -4.4]) * 1e-3


def curves() -> ProfileCurves:
    x_c = np.array([RADIUS + D_RADIUS_DG * (g - LN_C[1]) for g in LN_C])
    mags_soft, mags_shear = np.array([0.7, 2.0]), np.array([0.5, 0.85])
    # the change saturates with magnitude, as the simulator's does
    soft = np.array([SOFT_CHANGE * (m / 1.6) / (1 + 0.3 * (m - 1.6)) for m in mags_soft])
    shear = np.array([SHEAR_CHANGE * (m / 0.9) ** 2 for m in mags_shear])
    return ProfileCurves(LN_C, x_c, float(LN_C[1]), np.full(L, (0.3e-3) ** 2), 3,
                         {"nonlinear_bending": (mags_soft, LN_C[1:2], soft[None]),
                          "bias_shear_softness": (mags_shear, LN_C[1:2], shear[None])})


def captures_with(features: np.ndarray, rng) -> list[dict]:
    """Capture dicts whose mean radius per level is ``features`` (M, L), with a node harmonic (k = 6) of
    random phase that the profile must ignore."""
    caps = []
    for m, x in enumerate(features):
        levels = []
        for li, z in enumerate(Z):
            node = 0.01 * np.exp(1j * rng.uniform(0, 2 * np.pi))
            a = [2 * x[li], 0, 0, 0, 0, 0, node.real]
            b = [0, 0, 0, 0, 0, 0, -node.imag]
            levels.append({"z_m": z, "a": a, "b": b})
        caps.append({"name": f"c{m}", "levels": levels})
    return caps


def sample(rng, cur, g, cause=None, m=0.0, n=6, sd=0.6e-3):
    x = cur.base(g)[0] + (cur.change(cause, m)[0] if cause else 0.0)  # K = 1: one shared profile
    return captures_with(x[None] + rng.normal(0, sd, (n, L)), rng)


def verdict(caps):
    fold_sets = folds(len(caps))
    null, cands = profile_candidates(caps, curves(), fold_sets, MIN_GAIN, ALPHA / 2)
    sig = [c for c in cands if c["significant"]]
    best = max(sig, key=lambda c: c["gain_penalised"], default=None)
    return null, cands, (best["cause"] if best else "none"), best


def test_features_read_back_the_mean_radius_and_the_free_harmonics_rms():
    rng = np.random.default_rng(0)
    x = RADIUS[None].repeat(3, axis=0)
    caps = captures_with(x, rng)
    assert np.allclose(profile_features(caps, free_rms=False), x, atol=1e-12)
    # with the free rms (the default since the eighth session): the node harmonic's rms (amplitude 10 mm, k = 6)
    # per level appended
    from sim.discovery import profile

    both = profile_features(caps, free_rms=True)
    assert both.shape == (3, 2 * L) and np.allclose(both[:, :L], x, atol=1e-12)
    assert np.allclose(both[:, L:], 0.01 / math.sqrt(2), atol=1e-12)
    assert profile_features(caps).shape[1] == (2 * L if profile.USE_FREE_RMS else L)


def test_the_bending_length_alone_is_fitted_where_no_cause_is_hidden():
    cur = curves()
    target = cur.base(LN_C[1] + 0.1)[0]
    p = fit_profile(cur, target, np.ones(L), None)
    assert p["g"] == pytest.approx(LN_C[1] + 0.1, abs=0.01)
    # a joint fit of a softening must find none, and keep the bending length
    q = fit_profile(cur, target, np.ones(L), "nonlinear_bending")
    assert q["m"] < 0.1 and q["g"] == pytest.approx(LN_C[1] + 0.1, abs=0.02)


@pytest.mark.parametrize("cause,m", [("nonlinear_bending", 1.5), ("bias_shear_softness", 0.85)])
def test_a_hidden_profile_cause_is_named_with_its_magnitude(cause, m):
    rng = np.random.default_rng(7 + int(10 * m))
    cur = curves()
    g = LN_C[1] - 0.05
    null, cands, named, best = verdict(sample(rng, cur, g, cause, m, sd=0.3e-3))
    assert named == cause
    value = best["params"]["softening"] if cause == "nonlinear_bending" else 1.0 - best["params"]["shear_ratio"]
    assert value == pytest.approx(m, rel=0.3)
    # jointly fitted, the bending length comes back too; the null's is pulled away to mimic the cause
    assert math.log(best["bending_length_m"]) == pytest.approx(g, abs=0.05)
    assert best["gain_penalised"] > MIN_GAIN and best["params_se"]


def test_no_profile_cause_is_named_on_noise():
    cur = curves()
    named = 0
    for trial in range(20):
        rng = np.random.default_rng(200 + trial)
        named += verdict(sample(rng, cur, LN_C[1] + rng.uniform(-0.2, 0.2)))[2] != "none"
    assert named <= 1


def test_a_profile_change_inside_the_simulation_noise_is_not_a_cause():
    # the captures (sd 0.1 mm) carry a softening change of norm ~2 mm over the levels, smaller than the
    # response drapes' own seed scatter along it (3 mm per level and drape, ~2.4 mm for the curve of 3
    # seeds): with that scatter in the test's variance it must not be named
    cur = curves()
    cur.seed_var = np.full(L, (3e-3) ** 2)
    rng = np.random.default_rng(31)
    change = cur.change("nonlinear_bending", 0.1)
    assert 1e-3 < np.linalg.norm(change) < 3e-3 * math.sqrt(2 / 3)
    assert verdict(sample(rng, cur, LN_C[1], "nonlinear_bending", 0.1, sd=0.1e-3))[2] == "none"


@pytest.mark.slow
def test_no_cause_is_named_on_a_simulated_stiff_fabric_without_one():
    """End to end through the simulator: a stiff isotropic fabric with nothing hidden (the truth drawn here,
    never passed on). Its drapes are nearly deterministic, so the profile causes' extra parameter can fit the
    response curves' own interpolation and seed errors; the verdict must still be none (the development
    case that was a false nonlinear_bending before the model-error terms)."""
    from scanner_io.meshio import SampleMeta
    from sim.discovery.pipeline import discover_captures
    from sim.discovery.placement import measure_placed_capture
    from sim.discovery.response import SimSettings
    from sim.discovery.synthetic import draw_truth, make_sample_set

    rng = np.random.default_rng(78)
    truth = draw_truth(rng, causes=("none",), strength=0.0, bending_length_range_m=(0.022, 0.032))
    meshes, meta = make_sample_set(truth, n_captures=6, seed=4)
    captures = [measure_placed_capture(mesh, meta, f"capture_{k}") for k, mesh in enumerate(meshes)]
    result = discover_captures(captures, SampleMeta(warp_angle_deg=meta.warp_angle_deg), seeds=[5, 6, 7],
                               settings=SimSettings())
    assert result["verdict"]["cause"] == "none", [(c["cause"], c["gain"], c["signature_p"])
                                                  for c in result["candidates"]]
    assert {"nonlinear_bending", "bias_shear_softness"} <= {c["cause"] for c in result["candidates"]}


def twin_curves(rng, n_units, sd_place=0.6e-3) -> tuple[ProfileCurves, np.ndarray]:
    """Curves with one twin per unit: each twin's profile is the shared one plus its own placement effect (a
    random shape, the same at every bending length and for the cause's variant, as a re-laid drape's is)."""
    base = curves()
    place = rng.normal(0, sd_place, (n_units, L)) * np.linspace(0.3, 1.0, L)
    x_c = base.x_c + place[None]  # (C, K, F)
    causes = {k: (m, g, np.repeat(d, n_units, axis=2)) for k, (m, g, d) in base.causes.items()}
    return ProfileCurves(base.ln_c, x_c, base.base_ln_c, base.seed_var, 3, causes), place


def twin_sample(rng, cur, place, g, cause=None, m=0.0, sd=0.1e-3):
    x = cur.base(g) + (cur.change(cause, m) if cause else 0.0)  # (K, F): each capture is its twin's placement
    return captures_with(x + rng.normal(0, sd, x.shape), rng)


def test_twins_at_the_captures_placements_take_the_placement_scatter_out():
    """Each capture's profile carries its own placement effect (0.6 mm sd, 6x the residual noise); with twins
    laid at the same placements it cancels: at most one cause on 10 null sets, and a softening of 0.5 is
    named with its magnitude."""
    named = 0
    for trial in range(10):
        rng = np.random.default_rng(400 + trial)
        cur, place = twin_curves(rng, 6)
        assert cur.paired
        caps = twin_sample(rng, cur, place, LN_C[1] + rng.uniform(-0.2, 0.2))
        null, cands = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)
        named += any(c["significant"] for c in cands)
    assert named <= 1
    rng = np.random.default_rng(450)
    cur, place = twin_curves(rng, 6)
    caps = twin_sample(rng, cur, place, LN_C[1], "nonlinear_bending", 0.5)
    null, cands = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)
    soft = next(c for c in cands if c["cause"] == "nonlinear_bending")
    assert soft["significant"] and soft["params"]["softening"] == pytest.approx(0.5, rel=0.3)


def _select_verdict(caps, cur):
    """The whole selection (locked family too) on profile-only captures: their 1st and 2nd harmonics are 0."""
    from sim.discovery.select import anisotropy_model, offset_model, select

    t_ref, d_ref = np.log([1.3, 2.0, 3.2]), np.array([0.0015, 0.003, 0.006])
    shape = np.linspace(0.1, 5.5, L)[None] * 1e-3
    models = [anisotropy_model(t_ref, (shape * t_ref[:, None]).astype(complex)),
              offset_model(d_ref, (-0.5 * shape / 1e-3 * d_ref[:, None]).astype(complex),
                           (-0.1 * shape * d_ref[:, None] / 0.005).astype(complex))]
    return select(caps, models, profile=lambda fs, a: profile_candidates(caps, cur, fs, MIN_GAIN, a)).verdict


def test_a_profile_fit_past_every_simulated_reference_is_unexplained_not_named():
    """Real fabric 06's false verdict: a profile shape no simulated drape has is absorbed by a softening
    extrapolated past its largest reference AND at a bending length past every simulated one. Such a fit is
    significant but not a finding: the verdict is `unexplained`. The same softening inside the references is
    named."""
    cur = curves()
    g_far = LN_C[2] + 0.2  # c 39 mm: beyond the simulated 21-32 mm
    rng = np.random.default_rng(61)
    caps = sample(rng, cur, g_far, "nonlinear_bending", 2.6, sd=0.2e-3)
    null, cands = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)
    soft = next(c for c in cands if c["cause"] == "nonlinear_bending")
    assert soft["significant"] and soft["extrapolated"] and soft["bending_length_extrapolated"]
    assert not soft["nameable"]
    v = _select_verdict(caps, cur)
    assert v["cause"] == "unexplained" and "nonlinear_bending" in v["profile_significant"]
    rng = np.random.default_rng(62)
    caps = sample(rng, cur, LN_C[1] - 0.05, "nonlinear_bending", 1.5, sd=0.2e-3)
    v = _select_verdict(caps, cur)
    assert v["cause"] == "nonlinear_bending" and v["params"]["softening"] == pytest.approx(1.5, rel=0.3)


def test_a_profile_fit_at_the_grid_edge_is_flagged():
    from sim.discovery.profile import G_SPAN, fit_at_edge

    cur = curves()
    g0 = cur.base_ln_c
    assert fit_at_edge(cur, "nonlinear_bending", {"g": g0 + G_SPAN, "m": 1.0}) == (True, True)
    assert fit_at_edge(cur, "bias_shear_softness", {"g": g0, "m": 0.98}) == (True, False)
    assert fit_at_edge(cur, "nonlinear_bending", {"g": g0 + 0.1, "m": 1.0}) == (False, False)


def test_the_feature_floor_is_the_vertex_noise_averaged_over_a_section():
    """A feature is a section's mean radius: the scanner's per-vertex noise averages down over the section's
    independent points, so the floor is far below the per-vertex 0.3 mm that capped the top level's weight
    (development shear 0.1 at c 14 mm: p 6.6e-3 with that floor, 2e-5 with this one)."""
    from sim.discovery import profile
    from sim.discovery.synthetic import VERTEX_NOISE_M

    assert profile.FEATURE_FLOOR_M == pytest.approx(VERTEX_NOISE_M / math.sqrt(profile.SECTION_INDEPENDENT_POINTS))
    x = np.tile(RADIUS, (6, 1))  # no scatter at all: every feature is weighted by the floor alone
    w = profile.feature_weights(x, folds(6))
    assert np.allclose(w, 1.0 / profile.FEATURE_FLOOR_M)


def _residual_no_cause_fits(rng) -> np.ndarray:
    """A random profile shape (L,) orthogonal to what the bending length and the catalogue's profile causes
    can make (their changes at every magnitude and d/d ln c): a repeatable residual that no cause fits."""
    cur = curves()
    span = [D_RADIUS_DG] + [cur.change(c, m)[0] for c in ("nonlinear_bending", "bias_shear_softness")
                            for m in (0.3, 0.7, 1.0, 1.5, 2.0) if not (c == "bias_shear_softness" and m > 0.98)]
    u, sv, _ = np.linalg.svd(np.array(span).T, full_matrices=False)
    q = u[:, sv > 1e-9 * sv[0]]  # the changes at several magnitudes share directions: their rank
    assert q.shape[1] < L
    r = rng.normal(size=L)
    r -= q @ (q.T @ r)
    return r / np.linalg.norm(r)


def test_a_repeatable_misfit_no_cause_fits_is_unexplained_and_noise_is_none():
    """`none` only when the base model is within the noise (issue 5): captures that repeat a profile shape no
    cause and no bending length makes (1.5 mm rms, 5x the 0.3 mm capture scatter; the shape drawn at random
    here, never passed on) get `unexplained` from the base-misfit test; the same captures without it, `none`.
    Real fabric 06 was `none` this way with the free-harmonic rms (its mean radius 2-3 mm off every
    isotropic drape, specimen scatter 0.3-0.7 mm)."""
    for trial in range(3):
        rng = np.random.default_rng(500 + trial)
        cur = curves()
        g = LN_C[1] + rng.uniform(-0.1, 0.1)
        shape = _residual_no_cause_fits(rng) * 1.5e-3 * math.sqrt(L)
        # each level's scatter exactly 0.3 mm: the fit's per-level weights are then equal, and a shape
        # orthogonal to what the causes make cannot be fitted by them in the weighted sense either
        noise = rng.normal(0, 1.0, (6, L))
        noise = (noise - noise.mean(axis=0)) / noise.std(axis=0, ddof=1) * 0.3e-3
        x = cur.base(g)[0]
        gap = captures_with(x[None] + shape[None] + noise, rng)
        v = _select_verdict(gap, cur)
        assert v["cause"] == "unexplained" and v.get("base_misfit"), v
        null, cands = profile_candidates(gap, cur, folds(6), MIN_GAIN, ALPHA / 2)
        assert not any(c["significant"] and c["nameable"] for c in cands)  # no cause fits it
        mt = null["misfit_test"]
        assert mt["significant"] and mt["p_value"] < ALPHA / 2 and mt["held_out_rms_mm"] > 3 * mt["noise_rms_mm"] / 2
        clean = captures_with(x[None] + noise, rng)
        assert _select_verdict(clean, cur)["cause"] == "none"


def test_the_base_misfit_test_rarely_fires_on_noise():
    """The misfit test's size: on 20 null sets (bending length alone, 0.6 mm scatter; 10 of them with twins
    at each capture's placement, 0.6 mm sd) at most one is `unexplained` by it (test level 0.005)."""
    fired = 0
    for trial in range(10):
        rng = np.random.default_rng(600 + trial)
        caps = sample(rng, curves(), LN_C[1] + rng.uniform(-0.2, 0.2))
        fired += profile_candidates(caps, curves(), folds(6), MIN_GAIN, ALPHA / 2)[0]["misfit_test"]["significant"]
        rng = np.random.default_rng(700 + trial)
        cur, place = twin_curves(rng, 6)
        caps = twin_sample(rng, cur, place, LN_C[1] + rng.uniform(-0.2, 0.2))
        fired += profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)[0]["misfit_test"]["significant"]
    assert fired <= 1


def test_the_base_misfit_test_reads_the_mean_radius_only():
    """With the free rms in the curves (2 L features) the misfit test still compares the mean radius alone:
    a systematic offset of the captures' free rms (real drapes' nodes are not the simulator's) is no base
    misfit, a mean-radius one is."""
    rng = np.random.default_rng(81)
    base = curves()
    free = np.full(L, 0.01 / math.sqrt(2))  # the test captures' node harmonic rms
    x_c = np.concatenate([base.x_c[:, 0], np.repeat(free[None], len(LN_C), axis=0) + 2e-3], axis=1)  # rms 2 mm off
    causes = {k: (m, g, np.concatenate([d, np.zeros_like(d)], axis=-1)) for k, (m, g, d) in base.causes.items()}
    cur = ProfileCurves(LN_C, x_c, base.base_ln_c, np.full(2 * L, (0.3e-3) ** 2), 3, causes)
    caps = captures_with(base.base(LN_C[1])[0][None] + rng.normal(0, 0.3e-3, (6, L)), rng)
    null, _ = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)
    assert null["misfit_test"]["features"] == "mean radius per level" and not null["misfit_test"]["significant"]
    shape = _residual_no_cause_fits(rng) * 1.5e-3 * math.sqrt(L)
    caps = captures_with(base.base(LN_C[1])[0][None] + shape[None] + rng.normal(0, 0.3e-3, (6, L)), rng)
    # (a cause may absorb part of the shape here, the per-level weights being uneven: only the test is asked)
    assert profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)[0]["misfit_test"]["significant"]


def test_a_cause_that_explains_an_established_misfit_is_named():
    """Once the base-misfit test has shown a repeatable profile misfit, the profile cause that explains it
    better held out than a free per-level offset is named, even where its own signature test falls short of
    the Bonferroni-split alpha (the premise, asserted: shear 0.4 at c ~ 26 mm, 0.6 mm scatter, this seed; the
    old rule said `unexplained`). An orthogonal misfit stays `unexplained` (the test above)."""
    from sim.discovery.select import attribute_misfit

    cur = curves()
    rng = np.random.default_rng(900)
    caps = sample(rng, cur, LN_C[1] + rng.uniform(-0.1, 0.1), "bias_shear_softness", 0.6, sd=0.6e-3)
    null, cands = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)
    shear = next(c for c in cands if c["cause"] == "bias_shear_softness")
    mt = null["misfit_test"]
    assert mt["significant"] and not shear["significant"] and shear["signature_p"] < ALPHA  # the premise
    assert attribute_misfit(mt, cands) is shear
    v = _select_verdict(caps, cur)
    assert v["cause"] == "bias_shear_softness" and v["attributed_to_misfit"] and v["base_misfit"]
    assert v["params"]["shear_ratio"] == pytest.approx(0.4, abs=0.15)
    # the free offset explaining more than the cause leaves it unexplained; a neutral fit is never named
    assert attribute_misfit({**mt, "gain_penalised": shear["gain_penalised"] + 0.01}, cands) is None
    neutral = {**shear, "params": {"shear_ratio": 1.0}}
    assert attribute_misfit(mt, [neutral]) is None
