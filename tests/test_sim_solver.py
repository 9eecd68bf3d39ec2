"""Solver behaviour: determinism, batching without cross-talk, seeds that matter, instability reported
with its cause, parameter validation, and the mesh's boundary ring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim.builder import build_drape_model, disc_grid
from sim.mesh import grid_mesh
from sim.params import ClothParams
from sim.solver import InstabilityError, solve

COARSE = 0.01  # m: small grids keep these tests fast


def _solve(params, seeds, steps=1200, **kw):
    model, init = build_drape_model(params, seeds, spacing=COARSE)
    return model, solve(model, init, max_steps=steps, speed_tol=kw.pop("speed_tol", 0.0), **kw)


def test_same_seed_same_result_and_seeds_differ():
    p = ClothParams.from_bending_length(0.015)
    _, a = _solve([p], [3])
    _, b = _solve([p], [3])
    _, c = _solve([p], [4])
    assert np.array_equal(a.positions, b.positions)
    assert np.abs(a.positions - c.positions).max() > 1e-4


def test_batch_has_no_cross_talk():
    # a cloth's result must not depend on which other cloths share its launch
    p1, p2 = ClothParams.from_bending_length(0.015), ClothParams.from_bending_length(0.03, areal_density=0.1)
    _, alone = _solve([p1], [7])
    _, batch = _solve([p2, p1, p2], [1, 7, 2])
    assert np.array_equal(alone.positions[0], batch.positions[1])
    assert not np.array_equal(batch.positions[0], batch.positions[2])  # different seeds


def test_converges_and_freezes_each_cloth():
    p = ClothParams.from_bending_length(0.03)
    model, res = _solve([p, p], [0, 1], steps=30000, speed_tol=1e-3)
    assert res.converged.all()
    assert (res.steps < 30000).all()
    assert res.speed.max() < 1e-3
    assert np.isfinite(res.positions).all()
    active = model.grid.active
    z = res.positions[0][active, 2]
    assert z.min() < -0.02  # it drapes
    assert z.max() <= 1e-6  # nothing rises above the pedestal top


def test_unconverged_is_reported():
    p = ClothParams.from_bending_length(0.02)
    _, res = _solve([p], [0], steps=200, speed_tol=1e-3)
    assert not res.converged[0]
    assert res.steps[0] == 200


def test_too_large_time_step_names_the_cause():
    p = ClothParams.from_bending_length(0.02)
    with pytest.raises(InstabilityError, match="time step .* too large for stretch stiffness"):
        model, init = build_drape_model([p], [0], spacing=COARSE, dt=0.003)
        solve(model, init, max_steps=4000)


def test_failed_cloth_in_batch_does_not_spoil_the_others():
    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p, p], [0, 0], spacing=COARSE)
    model.prm[1, 8] = 0.003  # kernels.P_DT: only cloth 1 gets an unstable step
    res = solve(model, init, max_steps=2000, raise_on_failure=False)
    assert res.failure[0] is None and "too large" in res.failure[1]
    assert np.isfinite(res.positions[0]).all()


@pytest.mark.parametrize("bad", [dict(bending_rigidity=-1.0), dict(bending_rigidity=1e-5, areal_density=0.0),
                                 dict(bending_rigidity=1e-5, bending_ratio=20.0),
                                 dict(bending_rigidity=1e-5, pedestal_diameter=0.4),
                                 dict(bending_rigidity=1e-5, offset_x=0.08),
                                 dict(bending_rigidity=float("nan"))])
def test_invalid_parameters_are_input_errors(bad):
    with pytest.raises(InputError):
        ClothParams(**bad).validate()


def test_bending_length_definition():
    p = ClothParams.from_bending_length(0.025, areal_density=0.15)
    assert p.bending_rigidity == pytest.approx(0.15 * 9.81 * 0.025 ** 3)
    assert p.bending_length == pytest.approx(0.025)
    cx, cy, ct = ClothParams(bending_rigidity=1e-5, bending_ratio=4.0).stencil_weights()
    assert (cx, cy) == pytest.approx((2e-5, 0.5e-5))
    assert (cx + cy + ct) / 4 == pytest.approx(1e-5)  # cylindrical rigidity at 45 deg = bias rigidity


@pytest.mark.parametrize("spacing", [0.01, 0.006, 0.004])
def test_mesh_ring_restores_the_sample_area(spacing):
    grid = disc_grid(0.30, spacing)
    model, _ = build_drape_model([ClothParams.from_bending_length(0.02)], [0], spacing=spacing)
    v, f = grid_mesh(grid, model.rest[0], 0.15)
    tri = v[f]
    area = 0.5 * np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]).sum()
    assert area == pytest.approx(math.pi * 0.15 ** 2, rel=2e-3)
    assert np.hypot(v[:, 0], v[:, 1]).max() <= 0.15 + 1e-9


def test_graph_replay_matches_direct_launches():
    # the CUDA path replays blocks of steps as a captured graph; Warp can capture on the CPU too, so the
    # capture logic (ping-pong buffers, record step, statistics) is checked here against direct launches
    import warp as wp

    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p, p], [0, 1], spacing=COARSE)
    direct = solve(model, init, max_steps=1000, check_every=100, speed_tol=0.0, use_graph=False)
    try:
        graph = solve(model, init, max_steps=1000, check_every=100, speed_tol=0.0, use_graph=True)
    except Exception as exc:  # pragma: no cover - older Warp without CPU capture
        if "capture" in str(exc).lower():
            pytest.skip(f"Warp {wp.__version__} cannot capture graphs on the CPU: {exc}")
        raise
    assert np.array_equal(direct.positions, graph.positions)
    assert np.allclose(direct.speed, graph.speed) and np.array_equal(direct.steps, graph.steps)


def test_callback_sees_every_check_and_the_cloth_moving():
    from sim.solver import SolveProgress

    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p, p], [0, 1], spacing=COARSE)
    reference = solve(model, init, max_steps=1000, check_every=100, speed_tol=0.0)
    seen = []

    def watch(progress):
        assert isinstance(progress, SolveProgress)
        seen.append((progress.steps, progress.speed.copy(), progress.positions(), progress.positions(1)))

    res = solve(model, init, max_steps=1000, check_every=100, speed_tol=0.0, callback=watch)
    assert [s for s, *_ in seen] == list(range(100, 1001, 100))  # one call per convergence check
    assert np.array_equal(res.positions, reference.positions)  # watching does not change the solve
    assert np.array_equal(seen[-1][2], res.positions)  # the last check sees the final state
    assert np.array_equal(seen[-1][3], res.positions[1])  # one cloth's positions: that cloth
    z = [pos[:, model.grid.active, 2].min() for _, _, pos, _ in seen]
    assert z[0] > z[-1] + 0.01  # the cloth falls while the callback watches
    assert all(np.all(sp > 0) for _, sp, *_ in seen)  # window speeds of moving cloths


def test_callback_cancels_early_and_leaves_the_model_reusable():
    from sim.solver import SolveCancelled

    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p], [0], spacing=COARSE)
    reference = solve(model, init, max_steps=800, check_every=100, speed_tol=0.0)
    calls = []

    def stop_at_third(progress):
        calls.append(progress.steps)
        return len(calls) < 3

    with pytest.raises(SolveCancelled) as cancelled:
        solve(model, init, max_steps=800, check_every=100, speed_tol=0.0, callback=stop_at_third)
    assert calls == [100, 200, 300] and cancelled.value.steps == 300  # stopped at that check, no later

    class Abort(Exception):
        pass

    def raise_own(progress):
        raise Abort()

    with pytest.raises(Abort):  # the callback's own exception propagates unchanged
        solve(model, init, max_steps=800, check_every=100, speed_tol=0.0, callback=raise_own)
    again = solve(model, init, max_steps=800, check_every=100, speed_tol=0.0, callback=lambda progress: None)
    assert np.array_equal(again.positions, reference.positions)  # nothing of the stopped solves lingers
    assert np.array_equal(again.steps, reference.steps)


def test_simulate_drapes_threads_the_callback():
    from sim.drape import simulate_drapes
    from sim.solver import SolveCancelled

    p = ClothParams.from_bending_length(0.02)
    models = []
    # one thread: spread over threads, each group's solve has its own model (tests/test_sim_batch.py tests that)
    batch = simulate_drapes([p, p, p], [0, 1, 2], spacing=COARSE, max_steps=400, batch_size=2, threads=1,
                            measure_meshes=False, callback=lambda progress: models.append(progress.model))
    assert len(batch.drapes) == 3
    firsts = [m for k, m in enumerate(models) if k == 0 or m is not models[k - 1]]
    assert [m.n_cloths for m in firsts] == [2, 1]  # each batch's own model
    with pytest.raises(SolveCancelled):
        simulate_drapes([p], [0], spacing=COARSE, max_steps=400, measure_meshes=False,
                        callback=lambda progress: False)
