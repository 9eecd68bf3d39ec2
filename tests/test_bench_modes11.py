"""The grid-to-grid transfer of benchmarks/sim_modes11.py, on which its relax runs (docs/simulator.md, "Node-count
selection under refinement (session 9)") rest: a drape carried from 3 to 6 mm is the 3 mm drape at the shared nodes
(to 1 um: scipy's cubic spline is a global fit), a smooth displacement carried from 6 to 3 mm is reproduced to
interpolation accuracy inside and only roughly (nearest-node extrapolation) on the outer ring, and the target's held
nodes stay flat in the clamp. numpy only (no simulation)."""

import importlib.util
import pathlib

import numpy as np
import pytest

from sim.builder import build_drape_model
from sim.params import ClothParams

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def modes11():
    spec = importlib.util.spec_from_file_location("sim_modes11", ROOT / "benchmarks" / "sim_modes11.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _smooth_drape(model):
    """A smooth, non-trivial displacement of the overhang (angular harmonics 3 and 10, radial ramp), in metres."""
    x = model.rest[0]
    r = np.hypot(x[:, 0], x[:, 1])
    phi = np.arctan2(x[:, 1], x[:, 0])
    ramp = np.clip((r - 0.09) / 0.06, 0.0, None) ** 2
    d = np.zeros_like(x)
    d[:, 2] = -0.04 * ramp * (1 + 0.2 * np.cos(3 * phi + 0.4))
    d[:, 0] = 0.01 * ramp * np.cos(10 * phi) * np.cos(phi)
    d[:, 1] = 0.01 * ramp * np.cos(10 * phi) * np.sin(phi)
    held = model.clamp[:, 2] > 0.5
    d[held] = 0.0
    d[~model.grid.active] = 0.0
    return x + d, held


def test_fine_to_coarse_is_injection(modes11):
    p = ClothParams.from_bending_length(0.02)
    fine, _ = build_drape_model([p], [0], spacing=0.003)
    coarse, _ = build_drape_model([p], [0], spacing=0.006)
    pos, _ = _smooth_drape(fine)
    held = coarse.clamp[:, 2] > 0.5
    out = modes11.transfer(fine.grid, fine.rest[0], pos, coarse.grid, coarse.rest[0], held)
    # every 6 mm node is a 3 mm node: find it by its material coordinates
    uv_f = fine.grid.material_coords()
    index = {(round(u / 0.003), round(v / 0.003)): k for k, (u, v) in enumerate(uv_f)}
    act = coarse.grid.active & ~held
    ks = [index[(round(u / 0.003), round(v / 0.003))] for u, v in coarse.grid.material_coords()[act]]
    assert np.abs(out[act] - pos[ks]).max() < 1e-6  # 0.65 um measured, on displacements of up to 4 cm
    assert np.abs(out[held] - coarse.rest[0][held]).max() == 0.0  # held nodes flat in the clamp


def test_coarse_to_fine_interpolates_a_smooth_map(modes11):
    p = ClothParams.from_bending_length(0.02)
    fine, _ = build_drape_model([p], [0], spacing=0.003)
    coarse, _ = build_drape_model([p], [0], spacing=0.006)
    pos_c, _ = _smooth_drape(coarse)
    exact, held_f = _smooth_drape(fine)
    out = modes11.transfer(coarse.grid, coarse.rest[0], pos_c, fine.grid, fine.rest[0], held_f)
    # more than 2.5 coarse cells inside the rim: the spline's own error (measured 0.1 mm on displacements of 4 cm)
    inner = fine.grid.active & (np.hypot(*fine.rest[0][:, :2].T) < 0.135)
    err = np.abs(out[inner] - exact[inner]).max()
    assert err < 2e-4, err
    # the outer ring: the nearest-node fill outside the coarse disc flattens the steep edge (measured 4.6 mm); the relax
    # runs start that much off at the rim and relax it out (docs/simulator.md: start DC +1.6 points, back to within 0.01)
    rim = fine.grid.active & ~inner
    assert np.abs(out[rim] - exact[rim]).max() < 6e-3
    assert np.abs(out[held_f] - fine.rest[0][held_f]).max() == 0.0
