"""The captured-graph path of the try-on solver (used on CUDA, where a step is ~40 launches) replays the
same launches as the direct path: Warp can capture graphs on the CPU too, so it is checked here to give the
same positions, bit for bit, as stepping directly."""

from __future__ import annotations

import numpy as np

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.model import build_model
from sim.tryon.settle import settle


def test_graph_replay_matches_direct_stepping(monkeypatch):
    import warp as wp

    replays = []
    replay = wp.capture_launch
    monkeypatch.setattr(wp, "capture_launch", lambda graph, *a, **k: (replays.append(graph), replay(graph, *a, **k)))
    body = make_body()
    garment = make_garment("skirt", body, length=0.3, spacing=0.05, seed=0)
    model = build_model(garment, ClothParams.from_bending_length(0.02))
    # 250 steps: two captured blocks of 100 and a direct tail of 50 (the odd block is not captured)
    runs = [settle(model, garment, body, max_steps=250, check_every=100, use_graph=g, speed_tol=0.0)
            for g in (False, True)]
    assert runs[0].steps == runs[1].steps == 250
    assert len(replays) == 2  # the graph run really replayed a captured graph, twice
    moved = np.linalg.norm(runs[0].positions - garment.positions, axis=1).max()
    assert moved > 0.01  # it has fallen, so the comparison is not of two unchanged meshes
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
