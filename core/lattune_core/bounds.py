"""Bounds on the weights by substitution, so optimisers can run unconstrained.

p = (p_max − p_min)/2 · tanh(p̃) + (p_max + p_min)/2 maps all of ℝ onto
(p_min, p_max). Near p_min, dp/dp̃ ≈ 2(p − p_min): steps in p̃ act like steps in
log p, which is the natural scale of cost weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
