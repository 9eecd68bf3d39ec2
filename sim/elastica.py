"""Reference solution for validation: the heavy cantilever elastica (numpy only).

A strip of length L, clamped horizontally at s = 0, bends under its own weight q = w g per unit area. With
theta(s) the slope below the horizontal, moment balance gives B theta'' = -q (L - s) cos(theta),
theta(0) = 0 and theta'(L) = 0 (free end). Only the bending length c = (B / q)^(1/3) enters, through L/c.
Solved by shooting on theta'(0) with a fixed-step RK4 integration and bisection.
"""

from __future__ import annotations

import math

import numpy as np


def _integrate(kappa0: np.ndarray, lam: np.ndarray, n: int):
    """theta(s) (n+1, k) and theta'(1) (k,) on [0, 1] (length unit L) for lam = (L/c)^3, vectorised over k."""
    h = 1.0 / n
    kappa0 = np.atleast_1d(np.asarray(kappa0, dtype=float))
    lam = np.broadcast_to(np.asarray(lam, dtype=float), kappa0.shape)

    def rhs(s, th, om):
        return om, -lam * (1.0 - s) * np.cos(th)

    th = np.zeros_like(kappa0)
    om = kappa0.copy()
    theta = np.empty((n + 1, len(kappa0)))
    theta[0] = 0.0
    for k in range(n):
        s = k * h
        a1, b1 = rhs(s, th, om)
        a2, b2 = rhs(s + h / 2, th + h / 2 * a1, om + h / 2 * b1)
        a3, b3 = rhs(s + h / 2, th + h / 2 * a2, om + h / 2 * b2)
        a4, b4 = rhs(s + h, th + h * a3, om + h * b3)
        th = th + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        om = om + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        theta[k + 1] = th
    return theta, om


def _shapes(length: float, bending_lengths: np.ndarray, n: int = 400) -> np.ndarray:
    """(k, n+1, 2) elastica shapes (x, z), z negative downward, one per bending length."""
    c = np.atleast_1d(np.asarray(bending_lengths, dtype=float))
    lam = (length / c) ** 3
    lo, hi = np.zeros_like(lam), lam.copy()  # theta'(0) lies in [0, lam] because cos <= 1
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        _, end = _integrate(mid, lam, n)
        too_much = end > 0  # too much curvature at the clamp leaves the free end curved back
        hi = np.where(too_much, mid, hi)
        lo = np.where(too_much, lo, mid)
    theta, _ = _integrate(0.5 * (lo + hi), lam, n)
    ds = length / n
    x = np.concatenate([np.zeros((1, len(c))), np.cumsum(0.5 * (np.cos(theta[1:]) + np.cos(theta[:-1])) * ds, 0)])
    z = -np.concatenate([np.zeros((1, len(c))), np.cumsum(0.5 * (np.sin(theta[1:]) + np.sin(theta[:-1])) * ds, 0)])
    return np.stack([x.T, z.T], axis=2)


def cantilever_shape(length: float, bending_length: float, n: int = 400) -> np.ndarray:
    """(n+1, 2) points (x, z) of the heavy elastica, z downward negative, clamp at the origin."""
    return _shapes(length, np.array([bending_length]), n)[0]


def tip_deflection(length: float, bending_length: float) -> float:
    """Vertical drop of the free end (m, positive)."""
    return float(-cantilever_shape(length, bending_length)[-1, 1])


def bending_length_from_tip(length: float, deflection: float) -> float:
    """Invert the elastica: the bending length whose cantilever of ``length`` drops by ``deflection``
    (the drop falls monotonically with c; two rounds of tabulation and interpolation in log c)."""
    if not 0 < deflection < length:
        raise ValueError("deflection must lie between 0 and the strip length")
    lo, hi = 0.05 * length, 20.0 * length
    for _ in range(3):
        c = np.geomspace(lo, hi, 41)
        drop = -_shapes(length, c, 300)[:, -1, 1]
        k = int(np.clip(np.searchsorted(-drop, -deflection), 1, len(c) - 1))
        lo, hi = c[k - 1], c[k]
    t = (deflection - drop[k - 1]) / (drop[k] - drop[k - 1])
    return float(np.exp(np.log(c[k - 1]) + t * (np.log(c[k]) - np.log(c[k - 1]))))


def peirce_bending_length(length: float, tip_x: float, tip_drop: float) -> float:
    """Peirce's cantilever relation c = L (cos(theta/2) / (8 tan theta))^(1/3), theta = chord angle."""
    theta = math.atan2(tip_drop, tip_x)
    return length * (math.cos(theta / 2) / (8 * math.tan(theta))) ** (1.0 / 3.0)
