"""Fourier series of a section in polar form (paper Eq. 5-6).

    R(phi) = a0/2 + sum_{i=1..n} (a_i cos(i phi) + b_i sin(i phi))

Public API::

    from scanner_io.fourier import FourierSeries, fit_fourier, choose_order, angular_weights

The fit is least squares (Eq. 6) with two additions that make it stable on scanner data:

- each point is weighted by the angle it stands for (half the gap to each neighbour), so a densely
  sampled stretch does not outweigh a sparse one and the sum approximates the integral of the squared
  residual over phi;
- a Tikhonov roughness penalty ``smoothing * integral(R''(phi)^2 dphi)`` (= smoothing * pi * sum i^4
  (a_i^2 + b_i^2)). Over an angular gap the data say nothing, and without it the high harmonics swing
  freely there; with it the curve bridges the gap with the least-bent continuation. The default is small
  (1e-8: on a fully covered section harmonic 30 is damped by 0.8 %, harmonic 40 by 2.5 %), so covered
  stretches are fitted almost as by plain least squares.
  ``smoothing=0`` is plain (weighted) least squares and recovers noise-free series to machine precision.

Units: phi in radians, r and coefficients in metres (any unit works; the penalty scales with r).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner_io.errors import InputError

DEFAULT_SMOOTHING = 1e-8
MAX_ORDER = 40


@dataclass(frozen=True)
class FourierSeries:
    """A truncated Fourier series in DESIGN §5 layout: ``a = [a0..an]``, ``b = [0, b1..bn]``."""

    a: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float)
        if a.ndim != 1 or a.shape != b.shape or len(a) < 1:
            raise ValueError("FourierSeries needs 1-D a and b of equal length n + 1")
        b = b.copy()
        b[0] = 0.0
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    @property
    def order(self) -> int:
        return len(self.a) - 1

    @property
    def mean_radius(self) -> float:
        """The mean of R over phi, a0/2."""
        return 0.5 * float(self.a[0])

    def __call__(self, phi, derivative: int = 0) -> np.ndarray:
        """R(phi) or its ``derivative``-th derivative with respect to phi."""
        phi = np.asarray(phi, dtype=float)
        i = np.arange(1, self.order + 1)
        arg = np.multiply.outer(phi, i)
        c, s = np.cos(arg), np.sin(arg)
        # d^k/dphi^k of a cos + b sin = i^k (a cos(x + k pi/2) + b sin(x + k pi/2))
        k = derivative % 4
        ak, bk = self.a[1:] * i ** derivative, self.b[1:] * i ** derivative
        if k == 0:
            val = c @ ak + s @ bk
        elif k == 1:
            val = -s @ ak + c @ bk
        elif k == 2:
            val = -(c @ ak + s @ bk)
        else:
            val = s @ ak - c @ bk
        return val + (0.5 * self.a[0] if derivative == 0 else 0.0)

    def amplitude(self) -> np.ndarray:
        """Amplitude per harmonic: ``[|a0/2|, sqrt(a_i^2 + b_i^2) ...]``."""
        amp = np.hypot(self.a, self.b)
        amp[0] = abs(0.5 * self.a[0])
        return amp

    def phase(self) -> np.ndarray:
        """Phase per harmonic, so that harmonic i is amp_i cos(i phi - phase_i); phase_0 = 0."""
        ph = np.arctan2(self.b, self.a)
        ph[0] = 0.0
        return ph

    def polar_area(self) -> float:
        """Area enclosed by the curve, 1/2 integral R^2 dphi = pi (a0^2/4 + 1/2 sum (a_i^2 + b_i^2))."""
        return float(np.pi * (0.25 * self.a[0] ** 2 + 0.5 * np.sum(self.a[1:] ** 2 + self.b[1:] ** 2)))

    def truncated(self, order: int) -> "FourierSeries":
        return FourierSeries(self.a[: order + 1], self.b[: order + 1])

    def to_dict(self) -> dict:
        return {"a": self.a.tolist(), "b": self.b.tolist()}


def angular_weights(phi: np.ndarray) -> np.ndarray:
    """The angle each sample stands for on the circle: half the gap to each neighbour (sums to 2 pi).

    A spacing more than 3 times both neighbouring spacings is a missing stretch (an angular gap), not a
    sample's share: it is clipped to 3 times the larger neighbour, so that the two points at its edges do
    not gain the weight of the whole gap. Sampling that is merely sparser in one region is not clipped.
    """
    phi = np.mod(np.asarray(phi, dtype=float), 2 * np.pi)
    n = len(phi)
    if n == 1:
        return np.array([2 * np.pi])
    order = np.argsort(phi)
    ps = phi[order]
    gaps = np.diff(np.concatenate([ps, [ps[0] + 2 * np.pi]]))
    if n >= 3:
        gaps = np.minimum(gaps, 3 * np.maximum(np.roll(gaps, 1), np.roll(gaps, -1)))
    w_sorted = 0.5 * (gaps + np.roll(gaps, 1))
    w = np.empty(n)
    w[order] = w_sorted
    return w * (2 * np.pi / w.sum())


def design_matrix(phi: np.ndarray, order: int) -> np.ndarray:
    """Columns [1/2, cos(phi), sin(phi), ..., cos(n phi), sin(n phi)] (Eq. 5)."""
    phi = np.asarray(phi, dtype=float)
    i = np.arange(1, order + 1)
    arg = np.multiply.outer(phi, i)
    m = np.empty((len(phi), 2 * order + 1))
    m[:, 0] = 0.5
    m[:, 1::2] = np.cos(arg)
    m[:, 2::2] = np.sin(arg)
    return m


def fit_fourier(phi, r, order: int, weights=None, smoothing: float = DEFAULT_SMOOTHING) -> FourierSeries:
    """Least-squares Fourier series of ``order`` through the polar points ``(phi, r)`` (Eq. 6).

    ``weights``: per-point weights; default :func:`angular_weights` (uneven sampling). ``smoothing``: the
    roughness penalty (see the module notes); 0 gives plain weighted least squares. Raises ``InputError``
    for NaN input, too few points for the order, or a negative order.
    """
    phi = np.asarray(phi, dtype=float).ravel()
    r = np.asarray(r, dtype=float).ravel()
    if phi.shape != r.shape:
        raise InputError(f"phi and r differ in length ({len(phi)} and {len(r)})")
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(r))):
        raise InputError("section points contain NaN or infinite values")
    order = int(order)
    if order < 0:
        raise InputError(f"Fourier order must be >= 0, got {order}")
    if len(phi) < 2 * order + 1 and smoothing <= 0:
        raise InputError(f"{len(phi)} points cannot determine a Fourier series of order {order} "
                         f"(need at least {2 * order + 1}); lower --order")
    if len(phi) == 0:
        raise InputError("no section points to fit")
    w = angular_weights(phi) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != phi.shape or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise InputError("weights must be finite, non-negative and one per point")
    lhs, n_pen = _system(phi, w, order, smoothing)
    rhs = np.concatenate([r * np.sqrt(w), np.zeros(n_pen)])
    coef = _solve(lhs, rhs)
    a = np.concatenate([[coef[0]], coef[1::2]])
    b = np.concatenate([[0.0], coef[2::2]])
    return FourierSeries(a, b)


def fit_fourier_many(phi, rs, order: int, weights=None, smoothing: float = DEFAULT_SMOOTHING) -> list[FourierSeries]:
    """:func:`fit_fourier` for several curves ``rs`` (L, N) sampled at the same angles ``phi`` (N), in one
    least-squares solve (the levels of a closed mesh section share the polar grid)."""
    phi = np.asarray(phi, dtype=float).ravel()
    rs = np.atleast_2d(np.asarray(rs, dtype=float))
    if rs.shape[1] != len(phi):
        raise InputError(f"curves have {rs.shape[1]} samples but phi has {len(phi)}")
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(rs))):
        raise InputError("section points contain NaN or infinite values")
    order = int(order)
    if order < 0 or (len(phi) < 2 * order + 1 and smoothing <= 0):
        raise InputError(f"{len(phi)} points cannot determine a Fourier series of order {order}")
    w = angular_weights(phi) if weights is None else np.asarray(weights, dtype=float).ravel()
    lhs, n_pen = _system(phi, w, order, smoothing)
    rhs = np.vstack([rs.T * np.sqrt(w)[:, None], np.zeros((n_pen, rs.shape[0]))])
    coef = _solve(lhs, rhs)
    return [FourierSeries(np.concatenate([[c[0]], c[1::2]]), np.concatenate([[0.0], c[2::2]])) for c in coef.T]


def fit_fourier_uniform(rs, order: int, smoothing: float = DEFAULT_SMOOTHING) -> list[FourierSeries]:
    """The same fit as :func:`fit_fourier` for curves ``rs`` (L, N) sampled on the uniform bin grid
    phi_k = (k + 1/2) 2 pi / N (a closed :class:`scanner_io.sections.Section`), by FFT.

    On that grid the columns of Eq. 6 are exactly orthogonal for order < N / 2, so least squares is a
    projection: a_i = (2 / N) sum r_k cos(i phi_k), damped by the penalty as 1 / (1 + smoothing i^4).
    """
    rs = np.atleast_2d(np.asarray(rs, dtype=float))
    n = rs.shape[1]
    order = int(order)
    if not 0 <= order < n / 2:
        raise InputError(f"order {order} needs more than {2 * order} samples per curve, got {n}")
    if not np.all(np.isfinite(rs)):
        raise InputError("section points contain NaN or infinite values")
    i = np.arange(order + 1)
    y = np.fft.rfft(rs, axis=1)[:, : order + 1] * np.exp(-1j * np.pi * i / n)
    damp = 1.0 / (1.0 + smoothing * i.astype(float) ** 4)
    a = (2.0 / n) * y.real * damp
    b = -(2.0 / n) * y.imag * damp
    b[:, 0] = 0.0
    return [FourierSeries(a[k], b[k]) for k in range(len(rs))]


def sample_uniform(series: FourierSeries, n: int, offset: float = 0.5) -> np.ndarray:
    """R at phi_k = (k + offset) 2 pi / n by inverse FFT (offset 1/2: the grid of :func:`fit_fourier_uniform`)."""
    if series.order >= n / 2:
        return series((np.arange(n) + offset) * 2 * np.pi / n)
    i = np.arange(series.order + 1)
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[: series.order + 1] = (series.a - 1j * series.b) * np.exp(2j * np.pi * i * offset / n) * (n / 2.0)
    spec[0] = series.a[0] * n / 2.0  # the mean a0/2, times n
    return np.fft.irfft(spec, n)


def _system(phi, w, order, smoothing):
    """Weighted design matrix with the roughness-penalty rows appended; returns it and the penalty row count."""
    m = design_matrix(phi, order)
    i = np.arange(1, order + 1, dtype=float)
    pen = np.zeros(2 * order + 1)
    pen[1::2] = pen[2::2] = np.pi * i ** 4 * smoothing * (w.sum() / (2 * np.pi))
    rows = np.diag(np.sqrt(pen))[pen > 0]
    return np.vstack([m * np.sqrt(w)[:, None], rows]), len(rows)


def _solve(lhs: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Least squares by Cholesky on the normal equations plus one refinement step.

    The Fourier design matrix is well conditioned (near-orthogonal columns, and the penalty bounds the
    rest), so this is as accurate as an SVD solve here and ~5-50x faster; an SVD-based ``lstsq``
    (which threads badly on a busy machine) is the fallback when the system is numerically singular.
    """
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    gram = lhs.T @ lhs
    try:
        factor = cho_factor(gram)
        coef = cho_solve(factor, lhs.T @ rhs)
        coef = coef + cho_solve(factor, lhs.T @ (rhs - lhs @ coef))
        diag = np.diag(factor[0])
        if np.min(diag) > 1e-7 * np.max(diag):
            return coef
    except LinAlgError:
        pass
    coef, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return coef


def choose_order(nodes: int, n_points: int | None = None, factor: int = 3, minimum: int = 6,
                 maximum: int = MAX_ORDER) -> int:
    """The documented order rule: ``factor x nodes`` (the residual of real drapes keeps falling up to about
    three times the node count), at least ``minimum``, at most ``maximum`` and at most what the points
    determine, ``(n_points - 1) // 2``."""
    order = max(minimum, factor * int(nodes))
    order = min(order, maximum)
    if n_points is not None:
        order = min(order, max(0, (int(n_points) - 1) // 2))
    return order


def fit_residual(series: FourierSeries, phi, r, weights=None) -> float:
    """Angle-weighted RMS of ``r - R(phi)`` (same units as r)."""
    phi = np.asarray(phi, dtype=float)
    w = angular_weights(phi) if weights is None else np.asarray(weights, dtype=float)
    res = np.asarray(r, dtype=float) - series(phi)
    return float(np.sqrt(np.sum(w * res ** 2) / np.sum(w)))
