"""SciPy's cubic smoothing spline, bit for bit: λ by generalised cross-validation, then the fit.

SciPy's ``make_smoothing_spline(x, y)`` (``lam=None``) minimises the GCV
criterion with Brent's bounded search over λ ∈ (0, n), some 40 evaluations,
each a Python loop over every point (the band product XᵀX and de Hoog's central
bands of a banded inverse, element by element): about 0.1 s per evaluation for
3 000 points, so the two coordinates of a 30 km stitched route took a minute,
seven in eight parts of a bag's import. Even with λ given it builds the penalty
E a point at a time in Python (0.15 s for the two coordinates of a 5-minute
bench bag's route, a third of the import's geometry). :class:`NaturalBasis`
builds the natural-spline design X, the penalty E and their band products once
for every coordinate fitted over the same abscissae; :meth:`~NaturalBasis.gcv_lambda`
evaluates the same criterion with the same floating-point operations in the
same order (NumPy where a loop runs across the points, the de Hoog recursion
compiled by numba), under the same search, and :meth:`~NaturalBasis.spline`
solves (X + λE) c = y and returns to the B-spline basis as SciPy does, so λ and
the spline are ``make_smoothing_spline``'s bit for bit (tests/test_gcv.py); the
criterion itself is Wahba's, following SciPy 1.17's ``_bsplines.py`` (BSD).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.interpolate import BSpline
from scipy.linalg import LinAlgError, cholesky_banded, solve_banded
from scipy.optimize import minimize_scalar


class NaturalBasis:
    """``make_smoothing_spline``'s natural-spline basis at abscissae ``x`` (unit weights).

    ``x`` ascending, at least five points; raises ValueError as SciPy does otherwise.
    """

    def __init__(self, x: np.ndarray) -> None:
        x = np.ascontiguousarray(x, dtype=float)
        if len(x) < 5:
            raise ValueError("``x`` and ``y`` length must be at least 5")
        if np.any(x[1:] - x[:-1] <= 0):
            raise ValueError("``x`` should be an ascending array")
        self.x = x
        self.design = _natural_design(x)  # X
        self.penalty = _penalty(x)  # E
        self.xtx = _band_product(self.design, self.design)
        self.xte = _band_product(self.design, self.penalty)

    def gcv_lambda(self, y: np.ndarray) -> float:
        """λ for ``make_smoothing_spline(x, y, lam=λ)``: the one it would choose with ``lam=None``.

        Raises ValueError as SciPy does where the criterion cannot be evaluated.
        """
        y = np.ascontiguousarray(y, dtype=float)
        args = (self.design, self.xtx, self.penalty, self.xte, y)
        est = minimize_scalar(_criterion, bounds=(0, len(self.x)), method="Bounded", args=args)
        if not est.success:
            raise ValueError(f"Unable to find minimum of the GCV function: {est.message}")
        return float(est.x)

    def spline(self, y: np.ndarray, lam: float) -> BSpline:
        """``make_smoothing_spline(x, y, lam=lam)``: the c of (X + λE) c = y in the natural
        basis, then the B-spline coefficients from its first and last two (SciPy's (2.2.10))."""
        if lam < 0.0:
            raise ValueError("Regularization parameter should be non-negative")
        x = self.x
        y = np.ascontiguousarray(y, dtype=float)
        t = np.r_[[x[0]] * 3, x, [x[-1]] * 3]
        c = solve_banded((2, 2), self.design + lam * self.penalty, y)
        c0, c1, cm0, cm1 = c[0:1], c[1:2], c[-1:-2:-1], c[-2:-3:-1]
        coefficients = np.r_[
            c0 * (t[5] + t[4] - 2 * t[3]) + c1,
            c0 * (t[5] - t[3]) + c1,
            c[1:-1],
            cm0 * (t[-4] - t[-6]) + cm1,
            cm0 * (2 * t[-4] - t[-5] - t[-6]) + cm1,
        ]
        return BSpline.construct_fast(t, coefficients, 3)


def _natural_design(x: np.ndarray) -> np.ndarray:
    """The design matrix in the natural-spline basis (5 bands, LAPACK storage), as SciPy's."""
    n = len(x)
    t = np.r_[[x[0]] * 3, x, [x[-1]] * 3]
    bspl = BSpline.design_matrix(x, t, 3)
    out = np.zeros((5, n))
    for i in range(1, 4):
        out[i, 2:-2] = bspl[i : i - 4, 3:-3][np.diag_indices(n - 4)]
    out[1, 1] = bspl[0, 0]
    out[2, :2] = ((x[2] + x[1] - 2 * x[0]) * bspl[0, 0], bspl[1, 1] + bspl[1, 2])
    out[3, :2] = ((x[2] - x[0]) * bspl[1, 1], bspl[2, 2])
    out[1, -2:] = (bspl[-3, -3], (x[-1] - x[-3]) * bspl[-2, -2])
    out[2, -2:] = (bspl[-2, -3] + bspl[-2, -2], (2 * x[-1] - x[-2] - x[-3]) * bspl[-1, -1])
    out[3, -2] = bspl[-1, -1]
    return out


def _divided_difference(points: np.ndarray) -> np.ndarray:
    """Coefficients of the divided difference on each row of ``points`` (m, k), product in order."""
    k = points.shape[1]
    out = np.empty(points.shape)
    for i in range(k):
        product = np.ones(len(points))
        for j in range(k):
            if j != i:
                product *= points[:, i] - points[:, j]
        out[:, i] = 1.0 / product
    return out


def _penalty(x: np.ndarray) -> np.ndarray:
    """The penalty matrix E (5 bands, LAPACK storage) of ∫f''², unit weights, as SciPy builds it."""
    n = len(x)
    out = np.zeros((5, n))
    out[2:, 0] = _divided_difference(x[None, :3])[0]
    out[1:, 1] = _divided_difference(x[None, :4])[0]
    windows = np.lib.stride_tricks.sliding_window_view(x, 5)
    out[:, 2 : n - 2] = ((x[4:] - x[:-4])[:, None] * _divided_difference(windows)).T
    out[:-1, -2] = -_divided_difference(x[None, -4:])[0]
    out[:-2, -1] = _divided_difference(x[None, -3:])[0]
    out *= 6
    return out


def _band_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 4 unique bands of the symmetric AᵀB of 5-banded A and B, summed in SciPy's order."""
    n = a.shape[1]
    out = np.zeros((4, n))
    for j in range(4):  # n ≥ 5
        m = n - j
        total = np.zeros(m)
        for k in range(5 - j):
            total = total + a[j + k, :m] * b[k, j : j + m]
        out[-j - 1, j:] = total
    return out


def _criterion(
    lam: float,
    design: np.ndarray,
    xtx: np.ndarray,
    penalty: np.ndarray,
    xte: np.ndarray,
    y: np.ndarray,
) -> float:
    """GCV(λ) = ‖(I − A)y‖² / n ÷ (1 − tr A / n)², A the smoothing matrix."""
    n = design.shape[1]
    c = solve_banded((2, 2), design + lam * penalty, y)
    spread = penalty * c
    ec = np.zeros(n)
    for j in range(5):  # row j of the bands: ec[i] += spread[j, i + 2 - j], j in order
        lo, hi = max(0, j - 2), min(n, n - 2 + j)
        ec[lo:hi] += spread[j, lo + 2 - j : hi + 2 - j]
    numerator = np.linalg.norm(lam * ec) ** 2 / n
    try:
        inverse = _inverse_bands(xtx + lam * xte)
    except LinAlgError:
        raise ValueError("Seems like the problem is ill-posed") from None
    trace = inverse * xtx
    trace[:-1] *= 2
    column = 0.0 + trace[0] + trace[1] + trace[2] + trace[3]
    total = np.cumsum(column)[-1]  # one addition after another, as Python's sum
    return numerator / (1 - total / n) ** 2


def _inverse_bands(a: np.ndarray) -> np.ndarray:
    """The 3 central bands of A⁻¹ (A 7-banded symmetric, upper LAPACK storage), row 0 zero."""
    u = cholesky_banded(a)
    for i in range(2, 5):
        u[-i, i - 1 :] /= u[-1, : -i + 1]
    d = 1.0 / (u[-1]) ** 2
    u[-1] /= u[-1]
    return _de_hoog(u, d)


@njit(cache=True)
def _de_hoog(u: np.ndarray, d: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Hutchinson and de Hoog's recursion from the last row up, A = UᵀD⁻¹U, U unit upper."""
    n = u.shape[1]
    b = np.zeros((4, n))
    for i in range(n - 1, -1, -1):
        reach = min(3, n - i - 1)
        for j in range(reach, -1, -1):
            total = 0.0
            if j == 0:
                for k in range(1, reach + 1):
                    total -= u[3 - k, i + k] * b[3 - k, i + k]
                total += d[i]
                b[3, i] = total
            else:
                for k in range(1, reach + 1):
                    diag = abs(k - j)
                    at = i + min(k, j)
                    total -= u[3 - k, i + k] * b[3 - diag, at + diag]
                b[3 - j, i + j] = total
    b[0, :] = 0.0
    return b
