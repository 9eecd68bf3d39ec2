"""The GUI's try-on view puts two fabrics' garments side by side on the same body in a real viser scene."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon


@pytest.fixture(scope="module")
def server():
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_two_fabrics_side_by_side(server):
    from workbench.app.tryon_view import SEPARATION, show_tryon_side_by_side

    results = [run_tryon(ClothParams.from_bending_length(c), garment="a-line", spacing=0.08, length=0.3,
                         max_steps=100) for c in (0.008, 0.035)]
    handles = show_tryon_side_by_side(server, results)
    frames = [handles["/tryon/fabric0"], handles["/tryon/fabric1"]]
    assert np.isclose(frames[1].position[0] - frames[0].position[0], SEPARATION)
    for k, r in enumerate(results):
        garment = handles[f"/tryon/fabric{k}/garment"]
        assert garment.vertices.shape == r.positions.shape
        assert "c = " in handles[f"/tryon/fabric{k}/label"].text
    assert handles["/tryon/fabric0/body"].vertices.shape == handles["/tryon/fabric1/body"].vertices.shape
