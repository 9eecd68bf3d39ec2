"""Model-free placement offsets: read off simulated drapes, and the across-capture test of a systematic one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.meshio import SampleMeta
from sim.discovery.placement import capture_offsets, hanging_area_offset, mean_offset_test
from sim.discovery.select import anisotropy_model, offset_model, select
from tests.test_discover_select import D_REF, P1, P2, Q2, T_REF, Z, captures_from, noisy


def test_offset_is_read_off_simulated_drapes():
    """The test draws the offset; the estimator sees only the draped meshes."""
    from sim.discovery.response import base_params
    from sim.drape import simulate_drapes

    rng = np.random.default_rng(31)
    meta = SampleMeta()
    d, a = rng.uniform(0.002, 0.006), rng.uniform(0, 2 * math.pi)
    truth = complex(d * math.cos(a), d * math.sin(a))
    base = base_params(0.02, meta)
    params = [base, dataclasses.replace(base, offset_x=truth.real, offset_y=truth.imag)]
    batch = simulate_drapes(params, [3, 3], spacing=0.012, device="cpu", max_steps=12000, measure_meshes=False)
    rp = 0.5 * meta.pedestal_diameter_m
    centred, moved = (hanging_area_offset(x.vertices, x.faces, rp) for x in batch.drapes)
    assert abs(centred) < 0.5e-3
    assert abs(moved - truth) < 0.25 * abs(truth) + 0.3e-3  # a few % low for stiffer fabrics; see the docs
    with pytest.raises(InputError):
        hanging_area_offset(batch.drapes[0].vertices, batch.drapes[0].faces, 1.0)  # nothing hangs


def test_mean_offset_test_holds_its_level_and_finds_a_systematic_offset():
    rng = np.random.default_rng(4)
    sd = 1e-3
    p_null = [mean_offset_test(rng.normal(0, sd, 6) + 1j * rng.normal(0, sd, 6))[1] for _ in range(2000)]
    assert 0.03 < np.mean(np.array(p_null) < 0.05) < 0.07  # its false-positive rate is its level
    w = 3e-3 * np.exp(0.7j) + rng.normal(0, sd, 6) + 1j * rng.normal(0, sd, 6)
    stat, p, s = mean_offset_test(w)
    assert p < 1e-3 and 0.4e-3 < s < 2e-3
    with pytest.raises(InputError):
        mean_offset_test(w[:2])


def _with_offsets(caps, w):
    for c, x in zip(caps, w):
        c["placement_offset_m"] = [x.real, x.imag]
    return caps


def test_selection_names_off_centre_from_placements_and_none_on_jitter():
    models = [anisotropy_model(T_REF, P2), offset_model(D_REF, P1, Q2)]
    rng = np.random.default_rng(21)
    d = rng.uniform(2e-3, 6e-3) * np.exp(1j * rng.uniform(0, 2 * np.pi))
    w = d + rng.normal(0, 1e-3, 6) + 1j * rng.normal(0, 1e-3, 6)
    # the harmonics carry only noise: the offset must be found from the placements alone
    caps = _with_offsets(captures_from(noisy(rng, 6, np.zeros((len(Z), 2), dtype=complex))), w)
    placements = capture_offsets(caps)
    sel = select(caps, models, placements)
    assert sel.verdict["cause"] == "off_centre"
    assert math.hypot(sel.verdict["params"]["dx_mm"] - 1000 * d.real,
                      sel.verdict["params"]["dy_mm"] - 1000 * d.imag) < 2.0
    named = 0
    for trial in range(10):
        rng = np.random.default_rng(200 + trial)
        w = rng.normal(0, 1e-3, 6) + 1j * rng.normal(0, 1e-3, 6)
        caps = _with_offsets(captures_from(noisy(rng, 6, np.zeros((len(Z), 2), dtype=complex))), w)
        named += select(caps, models, capture_offsets(caps)).verdict["cause"] != "none"
    assert named <= 1
    assert capture_offsets(captures_from(noisy(rng, 3, np.zeros((len(Z), 2), dtype=complex)))) is None


def test_base_bending_length_is_refined_to_the_captures():
    """The test draws the fabric's bending length; refinement starts 30 % off and sees only the captures."""
    from scanner_io.meshio import mesh_from_arrays
    from sim.discovery.response import SimSettings, base_params, refine_bending_length
    from sim.drape import simulate_drapes
    from sim.fitting.capture import FIT_LEVELS_Z_M, measure_at_levels

    rng = np.random.default_rng(8)
    truth = float(np.exp(rng.uniform(np.log(0.014), np.log(0.03))))
    meta = SampleMeta()
    settings = SimSettings(spacing=0.012, max_steps=12000)
    batch = simulate_drapes([base_params(truth, meta)] * 3, [11, 12, 13], spacing=settings.spacing, device="cpu",
                            max_steps=settings.max_steps, measure_meshes=False)
    caps = [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), meta, FIT_LEVELS_Z_M, check=False)
            for d in batch.drapes]
    start = truth * 1.3
    c, info = refine_bending_length(caps, start, meta, FIT_LEVELS_Z_M, [0, 1], settings)
    assert info["refined"] and not info["at_limit"]
    assert abs(c / truth - 1) < 0.1 < abs(start / truth - 1)


def test_specimens_are_held_out_whole():
    """Each specimen is laid once with its own offset and re-draped three times: the specimens' offsets are
    random (no systematic one), so with specimens as the units no cause may be named."""
    models = [anisotropy_model(T_REF, P2), offset_model(D_REF, P1, Q2)]
    named_by_specimen = named_by_capture = 0
    for trial in range(8):
        rng = np.random.default_rng(300 + trial)
        specimen_offset = rng.normal(0, 1.5e-3, 4) + 1j * rng.normal(0, 1.5e-3, 4)
        groups = np.repeat(np.arange(4), 3)
        w = specimen_offset[groups] + rng.normal(0, 0.2e-3, 12) + 1j * rng.normal(0, 0.2e-3, 12)
        caps = _with_offsets(captures_from(noisy(rng, 12, np.zeros((len(Z), 2), dtype=complex))), w)
        named_by_specimen += select(caps, models, capture_offsets(caps), groups).verdict["cause"] != "none"
        named_by_capture += select(caps, models, capture_offsets(caps)).verdict["cause"] != "none"
    assert named_by_specimen <= 1
    assert named_by_capture > named_by_specimen  # re-drapes treated as independent overstate the evidence
    with pytest.raises(InputError):
        select(caps, models, capture_offsets(caps), np.repeat(np.arange(2), 6))  # 2 specimens: too few


@pytest.mark.slow
def test_no_twin_second_harmonic_is_used_where_the_base_refinement_stops_at_its_bound(monkeypatch):
    """Real fabric 03's false anisotropy: its base bending length stopped at the refinement's bound, so the
    base model did not fit the fabric and the twins' own 2nd harmonic (drapes of that base) was subtracted
    as if it were the placement's. Here the start point is made 2.5 x too stiff (the truth is drawn by the
    test, never passed on), so the refinement (0.65-1.55 x start) cannot reach it: the twins' c_2 must not be
    read, and the verdict must say the base is at its bound."""
    from sim.discovery import pipeline
    from sim.discovery.placement import measure_placed_capture
    from sim.discovery.response import SimSettings
    from sim.discovery.synthetic import draw_truth, make_sample_set

    rng = np.random.default_rng(91)
    truth = draw_truth(rng, causes=("none",), strength=0.0, bending_length_range_m=(0.014, 0.02))
    meshes, meta = make_sample_set(truth, n_captures=3, seed=5, spacing=0.012, max_steps=12000)
    captures = [measure_placed_capture(mesh, meta, f"capture_{k}") for k, mesh in enumerate(meshes)]
    too_stiff = 0.045  # the refinement's lowest reach, 0.65 x 45 = 29 mm, is above the truth's range (14-20 mm)
    monkeypatch.setattr(pipeline, "base_bending_length", lambda caps, levels: (too_stiff, "test start"))
    calls = []
    real_twin_c2 = pipeline.twin_c2
    monkeypatch.setattr(pipeline, "twin_c2", lambda *a, **k: calls.append(1) or real_twin_c2(*a, **k))
    result = pipeline.discover_captures(captures, SampleMeta(warp_angle_deg=meta.warp_angle_deg), seeds=[0, 1],
                                        settings=SimSettings(spacing=0.012, max_steps=12000))
    assert result["baseline"]["bending_length_refinement"]["at_limit"]
    assert not calls
    assert result["verdict"].get("base_at_bound") is True
