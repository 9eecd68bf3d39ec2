"""The captured-graph path of the try-on solver (used on CUDA, where a step is ~40 launches) replays the
same launches as the direct path: Warp can capture graphs on the CPU too, so it is checked here to give the
same positions, bit for bit, as stepping directly."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.model import build_model
from sim.tryon.settle import settle


@pytest.mark.parametrize("phases", [{}, {"rest_damping": 4.0, "rest_phase_speed": 10.0, "final_iterations": 8,
                                         "final_phase_speed": 10.0},
                                    {"chebyshev_rho": 0.95, "iterations": 8, "membrane_multipliers": "one",
                                     "residual_tolerance": 0.001, "max_extra_iterations": 4},
                                    {"chebyshev_rho": 0.95, "iterations": 8, "symmetric_sweeps": True,
                                     "membrane_multipliers": "split", "residual_tolerance": 0.0,
                                     "max_extra_iterations": 4, "kinetic_damping": True,
                                     "kinetic_damping_speed": 10.0}],
                         ids=["fall", "rest and final phases from the first check",
                              "Chebyshev and residual-controlled iterations (a capture_while loop)",
                              "the tenth round's settle: split multipliers, kinetic damping from the first check"])
def test_graph_replay_matches_direct_stepping(monkeypatch, phases):
    """With ``phases`` forced at the first check, the second block is recaptured with the rest damping and
    the final phase's iterations: the recaptured graph must replay those, as the direct path steps them."""
    import warp as wp

    replays = []
    replay = wp.capture_launch
    monkeypatch.setattr(wp, "capture_launch", lambda graph, *a, **k: (replays.append(graph), replay(graph, *a, **k)))
    body = make_body()
    garment = make_garment("skirt", body, length=0.3, spacing=0.05, seed=0)
    model = build_model(garment, ClothParams.from_bending_length(0.02))
    # 250 steps: two captured blocks of 100 and a direct tail of 50 (the odd block is not captured)
    runs = [settle(model, garment, body, max_steps=250, check_every=100, use_graph=g, speed_tol=0.0, **phases)
            for g in (False, True)]
    if "rest_damping" in phases:
        assert runs[1].rest_phase_step == runs[1].final_phase_step == 100
    if "kinetic_damping" in phases:  # recaptured with the kinetic damping's launches, which stopped the cloth
        assert runs[1].kinetic_step == 100 and runs[0].kinetic_zeroings == runs[1].kinetic_zeroings > 0
    if "residual_tolerance" in phases:  # the loop ran, in both paths alike
        assert runs[0].extra_iterations == runs[1].extra_iterations > 0
    assert runs[0].steps == runs[1].steps == 250
    assert len(replays) == 2  # the graph run really replayed a captured graph, twice
    moved = np.linalg.norm(runs[0].positions - garment.positions, axis=1).max()
    assert moved > 0.01  # it has fallen, so the comparison is not of two unchanged meshes
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
