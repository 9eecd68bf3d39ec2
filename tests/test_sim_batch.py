"""A CPU batch spread over threads (sim.batch): each cloth's result is the one-launch result, bit for bit, in the
batch's order; failures, progress callbacks and cancellation behave as for one launch."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim import kernels as K
from sim.batch import THREADS_ENV, cpu_threads, interleaved_groups, solve_drapes
from sim.builder import build_drape_model
from sim.drape import simulate_drapes
from sim.fitting.simulate import drape_candidates
from sim.params import ClothParams
from sim.solver import InstabilityError, SolveCancelled

COARSE = 0.012  # m


def _mixed_batch():
    params = [ClothParams.from_bending_length(c) for c in (0.012, 0.03, 0.02, 0.012, 0.025)]
    return params, [0, 1, 2, 3, 4]


def test_groups_deal_every_cloth_once():
    groups = interleaved_groups(7, 3)
    assert [g.tolist() for g in groups] == [[0, 3, 6], [1, 4], [2, 5]]
    assert len(interleaved_groups(2, 8)) == 2  # never an empty group
    assert np.array_equal(np.sort(np.concatenate(interleaved_groups(11, 4))), np.arange(11))


def test_thread_count_from_argument_environment_and_cores(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "3")
    assert cpu_threads() == 3
    assert cpu_threads(1) == 1  # the argument wins
    monkeypatch.setenv(THREADS_ENV, "many")
    with pytest.raises(InputError, match=THREADS_ENV):
        cpu_threads()
    monkeypatch.delenv(THREADS_ENV)
    assert cpu_threads() >= 1
    with pytest.raises(InputError, match="at least 1"):
        cpu_threads(0)


def test_a_bad_thread_count_is_one_line_from_the_command_line(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, WORKBENCH_THREADS="0")
    r = subprocess.run([sys.executable, "-m", "workbench", "simulate", "--bending-length", "0.02", "--spacing", "0.012",
                        "--json", str(tmp_path / "out.json")], capture_output=True, text=True, env=env)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error:") and "Traceback" not in r.stderr


@pytest.mark.parametrize("threads", [2, 3])
def test_threaded_candidates_equal_one_launch(threads):
    params, seeds = _mixed_batch()
    one, _ = drape_candidates(params, seeds, COARSE, max_steps=3000, threads=1)
    many, _ = drape_candidates(params, seeds, COARSE, max_steps=3000, threads=threads)
    for a, b in zip(one, many):
        assert a.seed == b.seed and a.steps == b.steps and a.converged == b.converged
        assert np.array_equal(a.positions, b.positions)
    assert len({a.steps for a in one}) > 1  # the cloths differ, so a mix-up of the order would show


def test_threaded_drapes_equal_one_launch_and_keep_warm_starts():
    params, seeds = _mixed_batch()
    one = simulate_drapes(params, seeds, spacing=COARSE, max_steps=2000, measure_meshes=False, threads=1)
    many = simulate_drapes(params, seeds, spacing=COARSE, max_steps=2000, measure_meshes=False, threads=2)
    for a, b in zip(one.drapes, many.drapes):
        assert a.params == b.params and a.steps == b.steps and np.array_equal(a.vertices, b.vertices)
    # a warm start reaches the cloth it was given to, not a neighbour of its group
    flat, _ = drape_candidates(params, seeds, COARSE, max_steps=1000, threads=1)
    warm = [None, flat[1].positions, None, None, flat[4].positions]
    w1, _ = drape_candidates(params, seeds, COARSE, max_steps=1000, threads=1, warm_from=warm)
    w2, _ = drape_candidates(params, seeds, COARSE, max_steps=1000, threads=2, warm_from=warm)
    assert [d.warm for d in w2] == [False, True, False, False, True]
    for a, b in zip(w1, w2):
        assert a.steps == b.steps and np.array_equal(a.positions, b.positions)


def test_failure_is_reported_for_its_own_cloth_in_batch_order():
    soft = ClothParams.from_bending_length(0.02)
    model, _ = build_drape_model([soft], [0], spacing=COARSE)
    dt = float(model.prm[0, K.P_DT])  # stable for the soft cloth, not for one 400 x stiffer in-plane
    stiff = ClothParams.from_bending_length(0.02, stretch_stiffness=400 * soft.stretch_stiffness)
    params = [soft, soft, stiff, soft]
    _, res = solve_drapes(params, [0, 1, 2, 3], COARSE, dt=dt, threads=2, raise_on_failure=False, max_steps=1500)
    assert [f is None for f in res.failure] == [True, True, False, True]
    assert "stretch stiffness" in res.failure[2]
    assert np.isfinite(res.positions[[0, 1, 3]]).all()
    with pytest.raises(InstabilityError, match="stretch stiffness"):
        solve_drapes(params, [0, 1, 2, 3], COARSE, dt=dt, threads=2, max_steps=1500)


def test_callback_sees_every_cloth_on_several_threads_and_can_cancel():
    params, seeds = _mixed_batch()
    seen, threads = set(), set()

    def watch(progress):
        threads.add(threading.get_ident())
        assert progress.batch_cloths == len(params)
        assert len(progress.cloth_ids) == progress.model.n_cloths
        seen.update(progress.cloth_ids.tolist())
        return True

    solve_drapes(params, seeds, COARSE, threads=2, callback=watch, max_steps=400, check_every=200)
    assert seen == set(range(len(params))) and len(threads) == 2

    calls = []

    def stop(progress):
        calls.append(progress.steps)
        return False

    with pytest.raises(SolveCancelled):
        solve_drapes(params, seeds, COARSE, threads=2, callback=stop, max_steps=4000, check_every=200)
    assert max(calls) == 200  # every group stopped at its first check


def test_live_view_follows_its_one_cloth_across_threads():
    from sim.mesh import grid_mesh
    from workbench.app.simulation import LiveCloth

    params, seeds = _mixed_batch()
    sent = []
    live = LiveCloth(sent.append, every_s=0.0, cloth=3)  # cloth 3 sits in the second of two groups
    grid, res = solve_drapes(params, seeds, COARSE, threads=2, callback=live, max_steps=3000, check_every=200)
    final = [s for s in sent if s["settled"]]
    assert len(final) == 1 and len(sent) > 2
    v, _ = grid_mesh(grid, res.positions[3], 0.5 * params[3].sample_diameter)
    assert np.array_equal(final[0]["vertices"], v)
    assert final[0]["step"] <= res.steps.max()
