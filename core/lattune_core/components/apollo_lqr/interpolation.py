"""Apollo's ``Interpolation1D``: the gain schedulers' curve (``interpolation_1d.cc``).

``Init`` sorts the (speed, ratio) knots, scales the speeds to [0, 1] and fits Eigen's
interpolating B-spline of degree min(n − 1, 3) (``SplineFitting::Interpolate``: knots by
averaging the parameters, ``KnotAveraging``); ``Interpolate`` holds the end ratios outside
the speeds. The interpolant through given parameters and knots is unique, so SciPy's
B-spline with Eigen's knot vector is the same curve.

The curve is linear in the ratios: ratio(v) = Σⱼ bⱼ(v) ratioⱼ with bⱼ the curve through the
j-th unit vector (:meth:`Interpolation1D.basis`), which is what the kernel and the
sensitivities to each knot's ratio use.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

K_DOUBLE_EPSILON = 1e-6  # interpolation_1d.cc's kDoubleEpsilon


class Interpolation1D:
    """One scheduler: ``Init`` with (speed, ratio) pairs, then :meth:`interpolate`."""

    def __init__(self, xy: Sequence[tuple[float, float]]) -> None:
        if not xy:
            raise ValueError("Interpolation1D: empty input")
        data = sorted((float(x), float(y)) for x, y in xy)
        self.x = np.array([x for x, _ in data])
        self.y = np.array([y for _, y in data])
        self.x_min, self.x_max = float(self.x[0]), float(self.x[-1])
        self.y_start, self.y_end = float(self.y[0]), float(self.y[-1])
        self.degree = min(len(data) - 1, 3)
        self.knots = _knot_averaging(self._scaled(self.x), self.degree)
        self._spline = self._fit(self.y)

    def _scaled(self, x: np.ndarray) -> np.ndarray:
        if abs(self.x_max - self.x_min) < K_DOUBLE_EPSILON:
            return np.full_like(x, self.x_min)  # the source's ScaledValue, as written
        return (x - self.x_min) / (self.x_max - self.x_min)

    def _fit(self, y: np.ndarray) -> BSpline | None:
        if self.degree == 0:
            return None
        return make_interp_spline(self._scaled(self.x), y, k=self.degree, t=self.knots)

    def interpolate(self, x: float) -> float:
        if x < self.x_min:
            return self.y_start
        if x > self.x_max:
            return self.y_end
        if self._spline is None:
            return self.y_start
        return float(self._spline(self._scaled(np.array([x]))[0]))

    def basis(self, v: np.ndarray) -> np.ndarray:
        """bⱼ(vₖ) (n×K): ratio(vₖ) = bₖ · ratios, the knots in sorted order."""
        v = np.asarray(v, dtype=float)
        out = np.empty((len(v), len(self.x)))
        for j, unit in enumerate(np.eye(len(self.x))):
            spline = self._fit(unit)
            inside = (v >= self.x_min) & (v <= self.x_max)
            inner = spline(self._scaled(v[inside])) if spline is not None else unit[0]
            out[:, j] = np.where(v < self.x_min, unit[0], unit[-1])
            out[inside, j] = inner
        return out


def _knot_averaging(parameters: np.ndarray, degree: int) -> np.ndarray:
    """Eigen's ``KnotAveraging``: degree+1 zeros, the means of ``degree`` consecutive
    inner parameters, degree+1 ones."""
    n = len(parameters)
    knots = np.zeros(n + degree + 1)
    for j in range(1, n - degree):
        knots[j + degree] = parameters[j : j + degree].mean()
    knots[n:] = 1.0
    return knots
