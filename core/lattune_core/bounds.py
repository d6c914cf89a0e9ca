"""The tuned parameters' start values and bounds, and the substitution that lets optimisers
run unconstrained.

p = (p_max − p_min)/2 · tanh(p̃) + (p_max + p_min)/2 maps all of ℝ onto
(p_min, p_max). Near p_min, dp/dp̃ ≈ 2(p − p_min): steps in p̃ act like steps in
log p, which is the natural scale of cost weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

# Keep |tanh(p̃)| < 1 in floating point, so p stays strictly inside the bounds.
_EDGE = 1.0 - 1e-15


@dataclass(frozen=True)
class TanhBounds:
    p_min: np.ndarray
    p_max: np.ndarray

    @property
    def _half_range(self) -> np.ndarray:
        return (self.p_max - self.p_min) / 2.0

    @property
    def _mid(self) -> np.ndarray:
        return (self.p_max + self.p_min) / 2.0

    def to_weights(self, p_tilde: np.ndarray) -> np.ndarray:
        """p(p̃), clipped into [p_min, p_max] against rounding."""
        p = self._half_range * np.tanh(np.asarray(p_tilde, dtype=float)) + self._mid
        return np.clip(p, self.p_min, self.p_max)

    def to_free(self, p: np.ndarray) -> np.ndarray:
        """p̃(p) = artanh((p − mid)/half_range)."""
        y = (np.asarray(p, dtype=float) - self._mid) / self._half_range
        return np.arctanh(np.clip(y, -_EDGE, _EDGE))

    def jacobian(self, p_tilde: np.ndarray) -> np.ndarray:
        """dp/dp̃ (diagonal, as a vector)."""
        t = np.tanh(np.asarray(p_tilde, dtype=float))
        return self._half_range * (1.0 - t * t)


@dataclass(frozen=True)
class WeightBounds:
    """Start values p₀ and bounds p_min ≤ p ≤ p_max of the tuned parameters θ, by ``names``,
    validated so a tuner can trust them.

    A component's own are :func:`~lattune_core.problem.component_bounds`. ``log`` says which
    entries are searched in log space (the weights: their lower bound must be
    positive); the others (a plant's dead time or lag, a weight whose default
    is 0) may have 0 as lower bound and start on a bound (tuning starts such a free entry
    just inside it, :class:`~lattune_core.problem.TuningProblem`).
    """

    p0: np.ndarray
    p_min: np.ndarray
    p_max: np.ndarray
    names: tuple[str, ...]
    log: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "log", tuple(self.log) or (True,) * len(names))
        if len(self.log) != len(names):
            raise ConfigError("log needs one flag per parameter")
        for attr in ("p0", "p_min", "p_max"):
            arr = np.asarray(getattr(self, attr), dtype=float)
            if arr.shape != (len(names),):
                raise ConfigError(f"{attr} needs {len(names)} values ({', '.join(names)})")
            object.__setattr__(self, attr, arr)
        for i, name in enumerate(names):
            lo, start, hi = self.p_min[i], self.p0[i], self.p_max[i]
            if not np.all(np.isfinite([lo, start, hi])):
                raise ConfigError(f"{name}: start and bounds must be finite numbers")
            if self.log[i] and lo <= 0:
                raise ConfigError(f"{name}: lower bound must be positive, got {lo:g}")
            if self.log[i] and not lo < start < hi:
                raise ConfigError(
                    f"{name}: need lower < start < upper, got {lo:g} < {start:g} < {hi:g}"
                )
            if not self.log[i] and not (lo <= start <= hi and lo < hi):
                raise ConfigError(
                    f"{name}: need lower ≤ start ≤ upper, got {lo:g} ≤ {start:g} ≤ {hi:g}"
                )

    def values(self, which: str = "p0") -> dict[str, float]:
        """``p0``, ``p_min`` or ``p_max`` by name."""
        return {n: float(v) for n, v in zip(self.names, getattr(self, which), strict=True)}


def weights_dict(p: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    return {name: float(value) for name, value in zip(names, p, strict=True)}
