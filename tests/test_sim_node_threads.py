"""A single drape's nodes banded over two threads (sim.solver.solve's node_threads): the same bits as one thread,
the barrier that holds the bands in step, and the pace that picks banded or serial chunks."""

import threading
import time

import numpy as np
import pytest

from sim.batch import solve_drapes
from sim.builder import build_drape_model
from sim.params import ClothParams
from sim.bands import BandBarrier, BandPace, gathered_elements, node_bands
from sim.solver import solve

SPACING = 0.012  # a coarse grid keeps the test quick; the banding does not depend on the spacing
STEPS = 2000


def _drape(seed: int, **kw):
    model, init = build_drape_model([ClothParams.from_bending_length(0.02, **kw)], [seed], spacing=SPACING)
    return model, init


@pytest.fixture
def always_banded(monkeypatch):
    """Every chunk banded, whatever the timings (the pace would otherwise choose by the box's load)."""
    monkeypatch.setattr(BandPace, "next_banded", lambda self: True)


@pytest.mark.parametrize("seed", [0, 3])
def test_banded_steps_are_bit_identical_to_one_thread(always_banded, seed):
    model, init = _drape(seed)
    one = solve(model, init, max_steps=STEPS, check_every=200)
    model, init = _drape(seed)
    two = solve(model, init, max_steps=STEPS, check_every=200, node_threads=2)
    assert two.banded_fraction == 1.0
    assert one.banded_fraction is None
    assert np.array_equal(one.positions, two.positions)
    assert np.array_equal(one.steps, two.steps)
    assert np.array_equal(one.speed, two.speed) and np.array_equal(one.residual, two.residual)
    assert two.cpu_seconds > 0


def test_the_pace_tries_both_ways_and_the_result_does_not_depend_on_them():
    model, init = _drape(1)
    one = solve(model, init, max_steps=STEPS, check_every=200)
    model, init = _drape(1)
    two = solve(model, init, max_steps=STEPS, check_every=200, node_threads=2)
    assert 0.0 < two.banded_fraction < 1.0  # the first chunk banded, the second serial, then the faster
    assert np.array_equal(one.positions, two.positions)


def test_a_single_drape_of_a_batch_is_banded_when_there_are_cores(always_banded):
    p = [ClothParams.from_bending_length(0.02)]
    _, one = solve_drapes(p, [2], SPACING, threads=1, max_steps=STEPS, check_every=200)
    _, two = solve_drapes(p, [2], SPACING, threads=2, max_steps=STEPS, check_every=200)
    assert one.banded_fraction is None and two.banded_fraction == 1.0
    assert np.array_equal(one.positions, two.positions)
    # two cloths on two threads are one group each: no banding
    _, pair = solve_drapes(p * 2, [2, 3], SPACING, threads=2, max_steps=STEPS, check_every=200)
    assert pair.banded_fraction is None
    assert np.array_equal(pair.positions[0], one.positions[0])


def test_the_halo_is_what_makes_bands_exact():
    """A band's element pass must cover the nodes its gather reads around it (kernels.angle_gather): the band's own
    element nodes alone miss the terms of the neighbouring row."""
    model, _ = _drape(0)
    from sim.solver import angle_element_nodes

    nx, dim = model.grid.nx, model.grid.ncell
    moving = np.flatnonzero(model.moving_nodes()[0])
    elements = np.flatnonzero(angle_element_nodes(model)[0])
    bands = node_bands(moving, 2)
    assert sum(len(b) for b in bands) == len(moving) and abs(len(bands[0]) - len(bands[1])) <= 1
    for band in bands:
        halo = np.setdiff1d(gathered_elements(band, elements, nx, dim), band)
        assert len(halo) > 0
        assert np.isin(halo, elements).all()
        rows = np.unique(halo // nx)
        band_rows = np.unique(band // nx)
        # the halo lies in the band's rows or the row next to them (the gather reaches one row up and down)
        assert (np.min(np.abs(rows[:, None] - band_rows[None, :]), axis=1) <= 1).all()


def test_the_barrier_holds_two_parties_in_step():
    barrier, rounds = BandBarrier(2), 500
    arrived = [0, 0]
    ahead = []

    def party(me):
        for r in range(rounds):
            arrived[me] = r + 1
            barrier.wait(me)
            if arrived[1 - me] < r + 1:  # past round r only once the other has reached it
                ahead.append((me, r))

    other = threading.Thread(target=party, args=(1,))
    other.start()
    party(0)
    other.join(timeout=30)
    assert not other.is_alive() and ahead == []


def test_an_aborted_barrier_releases_the_waiting_party():
    barrier, seen = BandBarrier(2), []

    def waiter():
        try:
            barrier.wait(0)
        except threading.BrokenBarrierError:
            seen.append("broken")

    t = threading.Thread(target=waiter)
    t.start()
    barrier.abort(1)
    t.join(timeout=10)
    assert not t.is_alive() and seen == ["broken"]


def test_the_pace_runs_the_faster_way_and_re_times_the_other():
    pace = BandPace(probe_every=4)
    ways = []
    for _ in range(12):
        banded = pace.next_banded()
        ways.append(banded)
        pace.record(banded, 1.0 if banded else 2.0, 200)  # banded twice as fast
    assert ways[:2] == [True, False]
    assert ways.count(False) == 1 + len([k for k in range(3, 13) if k % 4 == 0])  # the start, then every 4th
    slow = BandPace(probe_every=4)
    ways = []
    for _ in range(12):
        banded = slow.next_banded()
        ways.append(banded)
        slow.record(banded, 3.0 if banded else 2.0, 200)  # banded slower (a busy core)
    assert ways.count(True) == 1 + len([k for k in range(3, 13) if k % 4 == 0])
    assert slow.banded_steps == 200 * ways.count(True)


def test_node_threads_must_be_a_positive_count():
    model, init = _drape(0)
    with pytest.raises(ValueError, match="node_threads"):
        solve(model, init, max_steps=10, node_threads=0)


def test_a_failing_band_stops_the_others_and_its_error_is_the_one_raised():
    from sim.bands import run_in_threads

    barrier = BandBarrier(2)

    def failing():
        try:
            barrier.wait(0)
            raise KeyError("band 0 failed")
        except BaseException:
            barrier.abort(0)
            time.sleep(0.2)  # the other band's BrokenBarrierError comes first
            raise

    def waiting():
        try:
            for _ in range(3):
                barrier.wait(1)
        except BaseException:
            barrier.abort(1)
            raise

    with pytest.raises(KeyError, match="band 0 failed"):
        run_in_threads([failing, waiting])


def test_simulate_drapes_reports_the_banded_share(always_banded):
    from sim.drape import simulate_drapes

    one = simulate_drapes([ClothParams.from_bending_length(0.02)], [0], spacing=SPACING, threads=1, max_steps=STEPS,
                          measure_meshes=False, raise_on_failure=False)
    two = simulate_drapes([ClothParams.from_bending_length(0.02)], [0], spacing=SPACING, threads=2, max_steps=STEPS,
                          measure_meshes=False, raise_on_failure=False)
    assert one.banded_fraction is None and two.banded_fraction == 1.0
    assert np.array_equal(one.drapes[0].vertices, two.drapes[0].vertices)
