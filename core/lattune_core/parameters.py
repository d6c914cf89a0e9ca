"""Parameterisations: the map from the tuned vector θ to the component's weights at each sample.

``constant`` (no knots): θ holds each weight once, p_k = θ at every sample, as in
the paper. ``speed_schedule``: θ holds each weight at K speed knots v₁ < … < v_K,
and at a sample of speed v the weight is interpolated log-linearly between the
two knots around v and held constant outside them (Apollo's convention):

    log w(v) = Σⱼ φⱼ(v) log w⁽ʲ⁾,   φ the piecewise-linear hat functions in v,

so ∂w(v)/∂w⁽ʲ⁾ = φⱼ(v) w(v) / w⁽ʲ⁾. Scaling every weight at one knot by a
common factor scales the weights at each sample by a power of it, which the MPC
ignores, so one weight per knot must be held (``w_u`` at every knot by default).

θ is laid out weight by weight: entry c·K + j is weight c at knot j.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class Schedule:
    """Weights constant (``speeds`` empty) or scheduled over the speed knots ``speeds`` (m/s)."""

    speeds: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        speeds = tuple(float(v) for v in self.speeds)
        object.__setattr__(self, "speeds", speeds)
        if not speeds:
            return
        if len(speeds) < 2:
            raise ConfigError(
                "schedule: speeds needs at least 2 knots (leave it out for constant weights)"
            )
        if not all(np.isfinite(v) and v >= 0 for v in speeds):
            raise ConfigError(f"schedule: speeds must be finite and ≥ 0 m/s, got {list(speeds)}")
        if any(b <= a for a, b in itertools.pairwise(speeds)):
            raise ConfigError(f"schedule: speeds must be strictly increasing, got {list(speeds)}")

    @property
    def kind(self) -> str:
        return "speed_schedule" if self.speeds else "constant"

    @property
    def knots(self) -> int:
        """K, the number of values each weight has in θ."""
        return max(1, len(self.speeds))

    def names(self, weights: Sequence[str]) -> tuple[str, ...]:
        """θ's entry names: the weight names, or ``w@v`` per knot (``w_d@15``)."""
        if not self.speeds:
            return tuple(weights)
        return tuple(f"{w}@{v:g}" for w in weights for v in self.speeds)

    def expand(self, values: Sequence[float], n_weights: int) -> np.ndarray:
        """θ from one value per weight (the same at every knot)."""
        return np.repeat(np.asarray(values, dtype=float), self.knots)[: n_weights * self.knots]

    def hats(self, v: np.ndarray) -> np.ndarray:
        """φⱼ(vₖ) (n×K): linear in v between neighbouring knots, held outside them."""
        v = np.asarray(v, dtype=float)
        if not self.speeds:
            return np.ones((len(v), 1))
        knots = np.asarray(self.speeds)
        # φⱼ is the piecewise-linear interpolant of the j-th unit vector over the knots,
        # and np.interp holds its end values outside them
        return np.column_stack([np.interp(v, knots, unit) for unit in np.eye(len(knots))])

    def per_sample(self, theta: np.ndarray, hats: np.ndarray, n_weights: int) -> np.ndarray:
        """The weights p_k (m × n × W; n = 1 for constant weights) for θ (m × W·K)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))[:, : n_weights * self.knots]
        if not self.speeds:
            return np.ascontiguousarray(theta[:, None, :])
        log_knots = np.log(theta.reshape(len(theta), n_weights, self.knots))
        return np.exp(np.matmul(hats, log_knots.transpose(0, 2, 1)))

    def factors(
        self, theta: np.ndarray, per_sample: np.ndarray, hats: np.ndarray, n_weights: int
    ) -> np.ndarray:
        """∂p_k,c/∂θ_(c,j) (m × n × W × K; ones for constant weights), for sensitivities."""
        m = len(per_sample)
        if not self.speeds:
            return np.ones((m, 1, n_weights, 1))
        knots = np.atleast_2d(theta)[:, : n_weights * self.knots].reshape(m, n_weights, -1)
        return hats[None, :, None, :] * per_sample[:, :, :, None] / knots[:, None, :, :]

    def describe(self) -> dict[str, object]:
        return {"kind": self.kind, "speeds": list(self.speeds)}


CONSTANT = Schedule()
