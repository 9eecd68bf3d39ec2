"""The seeded initial perturbation (sim.builder.perturbation) is a property of the seed and the sample, not of the
grid: peak A at the free edge, the same values at the same positions on every grid (docs/simulator.md, "The seed
perturbation's amplitude fixed (session 14)")."""

import dataclasses

import numpy as np
import pytest

from sim.builder import disc_grid, perturbation
from sim.params import ClothParams


def _grid_field(spacing: float, p: ClothParams, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The field on a centred sample's whole square grid, as build_drape_model evaluates it (corners outside the
    disc included), with the nodes' (x, y) and the active (sample) mask."""
    grid = disc_grid(p.sample_diameter, spacing)
    uv = grid.material_coords()
    field = perturbation(np.concatenate([uv, np.zeros((len(uv), 1))], axis=1), p, seed)
    return field, uv, grid.active


@pytest.mark.parametrize("seed", range(12))
def test_peak_on_the_sample_is_the_amplitude(seed):
    """On the 3 mm grid the outermost sample nodes lie within ~2 mm of the edge (ramp > 0.94): the peak on the
    sample is A to a few % and never above it (before session 14 it was 0.4-1 mm of the default 2 mm)."""
    p = ClothParams.from_bending_length(0.02)
    field, _, active = _grid_field(0.003, p, seed)
    peak = np.abs(field[active]).max()
    assert peak <= p.perturbation * (1 + 1e-6)
    assert peak >= 0.94 * p.perturbation


@pytest.mark.parametrize("seed", [0, 3])
def test_same_field_at_the_same_positions_on_every_grid(seed):
    """6, 4 and 3 mm grids share the nodes at multiples of 12 mm: the field there must not depend on the grid."""
    p = ClothParams.from_bending_length(0.02)
    values = []
    for spacing in (0.006, 0.004, 0.003):
        field, uv, active = _grid_field(spacing, p, seed)
        steps = np.round(uv / 0.012, 6)
        shared = np.all(steps == np.round(steps), axis=1) & active
        keys = {tuple(k): v for k, v in zip(np.round(steps[shared]).astype(int).tolist(), field[shared])}
        values.append(keys)
    common = set(values[0]) & set(values[1]) & set(values[2])
    assert len(common) > 300  # the 12 mm lattice inside a 30 cm disc (~490 points)
    for key in common:
        assert values[1][key] == pytest.approx(values[0][key], rel=1e-9, abs=1e-15)
        assert values[2][key] == pytest.approx(values[0][key], rel=1e-9, abs=1e-15)
    assert max(abs(values[0][k]) for k in common) > 0.5 * p.perturbation  # a real field, not zeros


def test_zero_amplitude_gives_zero_field():
    p = dataclasses.replace(ClothParams.from_bending_length(0.02), perturbation=0.0)
    field, _, _ = _grid_field(0.006, p, 2)
    assert np.all(field == 0.0)


def test_field_scales_linearly_and_vanishes_on_the_pedestal():
    p = ClothParams.from_bending_length(0.02)
    base, uv, _ = _grid_field(0.006, p, 5)
    doubled, _, _ = _grid_field(0.006, dataclasses.replace(p, perturbation=2 * p.perturbation), 5)
    np.testing.assert_allclose(doubled, 2 * base, rtol=1e-12)
    on_pedestal = np.hypot(uv[:, 0], uv[:, 1]) <= 0.5 * p.pedestal_diameter
    assert np.all(base[on_pedestal] == 0.0)
