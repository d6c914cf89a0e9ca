"""The tuning cost J: how far the closed loop drives from the recording, channel by channel.

J(p) = Σₜ (xₜ − C y_d,ₜ)ᵀ Q_J (xₜ − C y_d,ₜ), y_d = [d, θ, κ] recorded,
C y_d = [d, θ, κ, 0], Q_J = diag(1, 1, 1, 1e−8) / scale²: the tiny weight on κ̇
keeps the unmeasured state from drifting without letting it matter. The paper
sums the channels in their own units (every scale 1), so on the test track Δd²
is 99.96 % of J and κ plays no part; :class:`CostScales` divides each channel by
a scale, given or estimated from the recording's noise (``scale = "noise"``).
A drive carries its scales (``DriveLog.cost_scale``), so every backend,
evaluator and tuner weighs it the same way.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .drive import DriveLog

Q_J = np.array([1.0, 1.0, 1.0, 1e-8])
_SQRT_QJ = np.sqrt(Q_J)
CHANNELS = ("d", "theta", "kappa", "kappa_dot")


@dataclass(frozen=True)
class CostScales:
    """The config's ``[cost]``: what each channel's deviation is divided by in J."""

    scale: Literal["given", "noise"] = field(
        default="given",
        metadata={"help": "given: the scales below; noise: d, θ, κ by each drive's noise"},
    )
    d: float = field(default=1.0, metadata={"help": "m: the scale of Δd (paper: 1)"})
    theta: float = field(default=1.0, metadata={"help": "rad: the scale of Δθ (paper: 1)"})
    kappa: float = field(default=1.0, metadata={"help": "1/m: the scale of Δκ (paper: 1)"})
    kappa_dot: float = field(default=1.0, metadata={"help": "the scale of κ̇ (paper: 1)"})
    weighting: Literal["samples", "time"] = field(
        default="samples",
        metadata={"help": "a campaign's J counts each drive by its samples, or by its duration"},
    )

    def __post_init__(self) -> None:
        for name in CHANNELS:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"[cost] {name} must be a positive number, not {value!r}")
        if self.scale not in ("given", "noise"):
            raise ValueError(f"[cost] scale must be 'given' or 'noise', not {self.scale!r}")
        if self.weighting not in ("samples", "time"):
            raise ValueError(
                f"[cost] weighting must be 'samples' or 'time', not {self.weighting!r}"
            )

    @property
    def paper(self) -> bool:
        return self.scale == "given" and all(getattr(self, n) == 1.0 for n in CHANNELS)

    def for_drive(self, drive: DriveLog) -> tuple[float, float, float, float]:
        """The four scales for ``drive``: given, or its estimated noise for d, θ, κ."""
        given = tuple(float(getattr(self, name)) for name in CHANNELS)
        if self.scale == "given":
            return given  # type: ignore[return-value]
        return (*recording_noise(drive), given[3])  # type: ignore[return-value]


def recording_noise(drive: DriveLog) -> tuple[float, float, float]:
    """The white noise of the recorded d, θ, κ, from their second differences.

    A smooth motion's second difference over one sample is tiny; white noise of σ
    gives one of σ√6. The median absolute deviation keeps a manoeuvre's few large
    ones out of it. A channel without noise gets the smallest positive scale that
    keeps J finite.
    """
    out = []
    for values in (drive.d, drive.theta, drive.kappa):
        second = np.diff(values, 2)
        mad = float(np.median(np.abs(second - np.median(second)))) if second.size else 0.0
        out.append(max(1.4826 * mad / np.sqrt(6.0), 1e-12))
    return out[0], out[1], out[2]


def with_cost_scales(drives: Sequence[DriveLog], scales: CostScales) -> list[DriveLog]:
    """The drives carrying ``scales`` (the paper's: as they are)."""
    if scales.paper:
        return list(drives)
    return [dataclasses.replace(d, cost_scale=scales.for_drive(d)) for d in drives]


def weighted(drive: DriveLog, weight: float) -> DriveLog:
    """The drive with its J counted ``weight`` times (its scales divided by √weight)."""
    if weight == 1.0:
        return drive
    scale = np.asarray(drive.cost_scale or (1.0, 1.0, 1.0, 1.0)) / np.sqrt(weight)
    return dataclasses.replace(drive, cost_scale=tuple(float(x) for x in scale))


def channel_weights(drive: DriveLog) -> np.ndarray:
    """Q_J / scale² of the drive's channels (the paper's Q_J without scales)."""
    if drive.cost_scale is None:
        return Q_J
    return Q_J / np.asarray(drive.cost_scale, dtype=float) ** 2


def residuals(states: np.ndarray, drive: DriveLog) -> np.ndarray:
    """√(Q_J / scale²) (xₜ − C y_d,ₜ) for every sample, flattened, so that J = ‖r‖²."""
    root = _SQRT_QJ if drive.cost_scale is None else np.sqrt(channel_weights(drive))
    return ((states - drive.measured_states()) * root).ravel()


def tracking_cost(states: np.ndarray, drive: DriveLog) -> float:
    r = residuals(states, drive)
    return float(r @ r)


def deviations(states: np.ndarray, drive: DriveLog) -> dict[str, float]:
    """Σ Δd², Σ Δθ², Σ Δκ², as in the paper's Table II (unscaled)."""
    err = states[:, :3] - drive.measured_states()[:, :3]
    sq = np.sum(err * err, axis=0)
    return {"d": float(sq[0]), "theta": float(sq[1]), "kappa": float(sq[2])}


def channel_costs(states: np.ndarray, drive: DriveLog) -> dict[str, float]:
    """Each channel's part of J (scaled), summing to J."""
    err = states - drive.measured_states()
    parts = np.sum(err * err, axis=0) * channel_weights(drive)
    return dict(zip(CHANNELS, parts.astype(float).tolist(), strict=True))


def channel_shares(runs: Sequence[tuple[np.ndarray, DriveLog]]) -> dict[str, float]:
    """Each channel's share of J summed over (states, drive) pairs, 0…1."""
    totals = dict.fromkeys(CHANNELS, 0.0)
    for states, drive in runs:
        for name, part in channel_costs(states, drive).items():
            totals[name] += part
    whole = sum(totals.values())
    return {name: (part / whole if whole > 0 else float("nan")) for name, part in totals.items()}
