"""Sub-pixel laser stripe centres (Steger), frame checks and outlier rejection."""

from __future__ import annotations

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.render import splat_line
from scanner_io.stripes import FrameProblem, check_frame, stripe_points

H, W = 300, 400


def _draw(uv, weight, sigma):
    img = np.zeros((H, W))
    patch, (y0, y1, x0, x1) = splat_line((H, W), uv, weight, sigma)
    img[y0:y1, x0:x1] = patch
    return img


def _line_image(angle_deg: float, offset: float, sigma: float = 1.6, peak: float = 140.0, seed: int = 0,
                extra=None):
    """A straight stripe through (200, 150) + offset along its normal; returns (on, off, point, normal)."""
    rng = np.random.default_rng(seed)
    t = np.deg2rad(angle_deg)
    d = np.array([np.cos(t), np.sin(t)])
    n = np.array([-d[1], d[0]])
    p0 = np.array([200.0, 150.0]) + offset * n
    s = np.arange(-400, 400, 0.3)
    uv = p0 + s[:, None] * d
    ds = np.full(len(s), 0.3)
    sig = np.full(len(s), sigma)
    stripe = _draw(uv, ds * peak * np.sqrt(2 * np.pi) * sig, sig)
    if extra is not None:
        stripe += extra
    ambient = 20 + 10 * np.sin(np.arange(W) / 50.0)[None, :]
    on = np.clip(np.rint(ambient + stripe + rng.normal(0, 1.5, (H, W))), 0, 255).astype(np.uint8)
    off = np.clip(np.rint(ambient + rng.normal(0, 1.5, (H, W))), 0, 255).astype(np.uint8)
    return on, off, p0, n


@pytest.mark.parametrize("angle", [3.0, 30.0, 62.0, 88.0])
@pytest.mark.parametrize("offset", [0.0, 0.37])
def test_centres_are_sub_pixel_at_any_direction(angle, offset):
    on, off, p0, n = _line_image(angle, offset)
    sp = stripe_points(on, off)
    dist = (sp.uv - p0) @ n  # signed distance from the true centre line
    assert len(sp) > 250
    assert abs(np.median(dist)) < 0.05
    assert np.sqrt(np.mean(dist ** 2)) < 0.1
    assert np.abs(dist).max() < 0.5


def test_drawn_stripe_has_the_asked_profile():
    s = np.arange(-50, 450, 0.3)
    uv = np.c_[s, np.full(len(s), 150.3)]
    sig = np.full(len(s), 2.0)
    img = _draw(uv, 0.3 * 100 * np.sqrt(2 * np.pi) * sig, sig)
    col = img[:, 200]
    y = np.arange(H)
    assert col.max() == pytest.approx(100, rel=0.03)
    assert (col * y).sum() / col.sum() == pytest.approx(150.3, abs=0.01)
    assert np.sqrt((col * (y - 150.3) ** 2).sum() / col.sum()) == pytest.approx(2.0, rel=0.05)


def test_two_stripes_in_one_column_give_two_centres():
    s = np.arange(-50, 450, 0.3)
    uv = np.c_[s, np.full(len(s), 170.25)]
    sig = np.full(len(s), 1.6)
    second = _draw(uv, 0.3 * 140 * np.sqrt(2 * np.pi) * sig, sig)
    on, off, p0, n = _line_image(0.0, 0.0, extra=second)  # the first stripe at y = 150
    sp = stripe_points(on, off)
    cols = np.rint(sp.uv[:, 0]).astype(int)
    ys = sp.uv[(cols > 20) & (cols < 380), 1]
    assert np.all((np.abs(ys - 150.0) < 0.3) | (np.abs(ys - 170.25) < 0.3))
    assert np.sum(np.abs(ys - 150) < 0.3) > 300 and np.sum(np.abs(ys - 170.25) < 0.3) > 300


def test_isolated_specks_are_rejected():
    on, off, p0, n = _line_image(10.0, 0.0)
    rng = np.random.default_rng(5)
    ys, xs = rng.integers(5, H - 5, 60), rng.integers(5, W - 5, 60)
    away = np.abs((np.c_[xs, ys] - p0) @ n) > 12  # hot pixels off the stripe (on it they are signal)
    on[ys[away], xs[away]] = 255
    sp = stripe_points(on, off)
    dist = np.abs((sp.uv - p0) @ n)
    assert dist.max() < 0.6


def test_saturated_stripe_still_centred():
    on, off, p0, n = _line_image(20.0, 0.2, peak=600.0)
    assert (on == 255).sum() > 500
    sp = stripe_points(on, off)
    dist = (sp.uv - p0) @ n
    assert abs(np.median(dist)) < 0.05


def test_frame_problems_are_reported():
    with pytest.raises(FrameProblem, match="black"):
        check_frame(np.zeros((H, W), np.uint8), "cam0")
    with pytest.raises(FrameProblem, match="saturated"):
        check_frame(np.full((H, W), 255, np.uint8), "cam0")
    with pytest.raises(InputError, match="expected 400x300"):
        check_frame(np.zeros((10, 10), np.uint8), "cam0", expected_shape=(H, W))
    _, off, _, _ = _line_image(0, 0)
    with pytest.raises(FrameProblem, match="no laser"):
        stripe_points(off, off)
    with pytest.raises(InputError, match="differ in size"):
        stripe_points(off, off[:-1])
