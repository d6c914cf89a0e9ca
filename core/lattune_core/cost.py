"""The tuning cost J: how far the closed loop drives from the recording, channel by channel.

J(p) = Σₜ (xₜ − C y_d,ₜ)ᵀ Q_J (xₜ − C y_d,ₜ): channel i of the component's cost channels
(:class:`~.components.CostChannel`) compares column i of the simulated states xₜ with its
recorded field (C y_d; 0 for an unmeasured state), weighted by its Q_J entry / scale².
The paper planner's are [d, θ, κ, κ̇] against [d, θ, κ, 0] with Q_J = diag(1, 1, 1, 1e−8):
the tiny weight on κ̇ keeps the unmeasured state from drifting without letting it matter.
The paper sums the channels in their own units (every scale 1), so on the test track Δd²
is 99.96 % of J and κ plays no part; :class:`CostScales` divides each channel by a scale
keyed by its name, given or estimated from the recording's noise (``scale = "noise"``).
A drive carries its scales (``DriveLog.cost_scale``), so every backend, evaluator and tuner
weighs it the same way. A channel marked optional (a steering report) weighs 0 on a drive
without its recording.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .components import CostChannel
from .drive import DriveLog
from .errors import ConfigError

Channels = Sequence[CostChannel]
SETTINGS = ("scale", "steering", "weighting")  # the [cost] keys that are not channel scales


@dataclass(frozen=True)
class CostScales:
    """The config's ``[cost]``: what each channel's deviation is divided by in J.

    ``scales`` maps channel names to their scale (a channel not named keeps its
    component's default, :attr:`CostChannel.scale`); the names are checked against
    the component's channels where the config is read (:meth:`check`).
    """

    scale: Literal["given", "noise"] = field(
        default="given",
        metadata={
            "help": "given: the scales below; noise: the recorded channels by each drive's noise"
        },
    )
    scales: Mapping[str, float] = field(default_factory=dict)
    steering: Literal["auto", "on", "off"] = field(
        default="auto",
        metadata={
            "help": "an optional channel (a steering report): auto (where a drive has its "
            "recording), on (every drive must have one), off"
        },
    )
    weighting: Literal["samples", "time"] = field(
        default="samples",
        metadata={"help": "a campaign's J counts each drive by its samples, or by its duration"},
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "scales", dict(self.scales))
        for name, value in self.scales.items():
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"[cost] {name} must be a positive number, not {value!r}")
        if self.scale not in ("given", "noise"):
            raise ValueError(f"[cost] scale must be 'given' or 'noise', not {self.scale!r}")
        if self.steering not in ("auto", "on", "off"):
            raise ValueError(
                f"[cost] steering must be 'auto', 'on' or 'off', not {self.steering!r}"
            )
        if self.weighting not in ("samples", "time"):
            raise ValueError(
                f"[cost] weighting must be 'samples' or 'time', not {self.weighting!r}"
            )

    @classmethod
    def from_table(cls, table: Any, where: str = "cost") -> CostScales:
        """``[cost]`` as written: its settings and, under channel names, their scales."""
        if not isinstance(table, Mapping):
            raise ConfigError(f"[{where}] must be a table")
        settings = {k: v for k, v in table.items() if k in SETTINGS}
        scales = {k: v for k, v in table.items() if k not in SETTINGS}
        for name, value in scales.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}.{name} must be a number, not {value!r}")
        try:
            return cls(**settings, scales={k: float(v) for k, v in scales.items()})
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def check(self, channels: Channels, component: str) -> None:
        """Refuse a scale for a channel the component does not have."""
        names = [c.name for c in channels]
        unknown = sorted(set(self.scales) - set(names))
        if unknown:
            raise ConfigError(
                f"[cost] {', '.join(unknown)}: not a cost channel of {component} "
                f"(its channels: {', '.join(names)})"
            )

    def of(self, channel: CostChannel) -> float:
        return float(self.scales.get(channel.name, channel.scale))

    def to_table(self, channels: Channels) -> dict[str, Any]:
        """``[cost]`` for a component with ``channels``: settings, then every channel's scale."""
        out: dict[str, Any] = {"scale": self.scale}
        if any(c.optional for c in channels):
            out["steering"] = self.steering
        out["weighting"] = self.weighting
        out.update({c.name: self.of(c) for c in channels})
        return out

    def plain(self, channels: Channels) -> bool:
        """Every scale 1 and every channel on: the drives need no scales."""
        ones = all(self.of(c) == 1.0 for c in channels)
        return self.scale == "given" and ones and self.steering == "auto"

    def for_drive(self, drive: DriveLog, channels: Channels) -> tuple[float, ...]:
        """The scale of each channel for ``drive``: given, or its estimated noise for the
        recorded ones; inf switches an optional channel off."""
        out = []
        for channel in channels:
            scale = self.of(channel)
            if channel.optional:
                if self.steering == "off":
                    scale = float("inf")
                elif self.steering == "on" and recorded(drive, channel) is None:
                    raise ConfigError(
                        f"{drive.source or 'a drive'}: has no {channel.recorded} recording, "
                        f"which the {channel.name} channel compares with "
                        '([cost] steering = "on"); set steering = "auto" or "off"'
                    )
            if self.scale == "noise" and channel.recorded is not None and scale != float("inf"):
                values = recorded(drive, channel)
                if values is not None:
                    scale = noise_of(values)
            out.append(scale)
        return tuple(out)


def noise_of(values: np.ndarray) -> float:
    """The white noise of a recorded channel from its second differences (see below)."""
    second = np.diff(values, 2)
    mad = float(np.median(np.abs(second - np.median(second)))) if second.size else 0.0
    return max(1.4826 * mad / np.sqrt(6.0), 1e-12)


def recording_noise(drive: DriveLog) -> tuple[float, float, float]:
    """The white noise of the recorded d, θ, κ, from their second differences.

    A smooth motion's second difference over one sample is tiny; white noise of σ
    gives one of σ√6. The median absolute deviation keeps a manoeuvre's few large
    ones out of it. A channel without noise gets the smallest positive scale that
    keeps J finite.
    """
    d, theta, kappa = (noise_of(values) for values in (drive.d, drive.theta, drive.kappa))
    return d, theta, kappa


def with_cost_scales(
    drives: Sequence[DriveLog], scales: CostScales, channels: Channels
) -> list[DriveLog]:
    """The drives carrying ``scales`` (all 1: as they are)."""
    if scales.plain(channels):
        return list(drives)
    return [dataclasses.replace(d, cost_scale=scales.for_drive(d, channels)) for d in drives]


def weighted(drive: DriveLog, weight: float, channels: Channels) -> DriveLog:
    """The drive with its J counted ``weight`` times (its scales divided by √weight)."""
    if weight == 1.0:
        return drive
    scale = np.asarray(drive.cost_scale or (1.0,) * len(channels)) / np.sqrt(weight)
    return dataclasses.replace(drive, cost_scale=tuple(float(x) for x in scale))


def recorded(drive: DriveLog, channel: CostChannel) -> np.ndarray | None:
    """The recorded counterpart of ``channel`` (zeros for an unmeasured state; None: the
    drive has none)."""
    if channel.recorded is None:
        return np.zeros_like(drive.d)
    return getattr(drive, channel.recorded)


def measured(drive: DriveLog, channels: Channels) -> np.ndarray:
    """C y_d: each channel's recorded values per sample (n × channels; 0 where missing)."""
    columns = [recorded(drive, c) for c in channels]
    return np.column_stack([np.zeros_like(drive.d) if c is None else c for c in columns])


def channel_weights(drive: DriveLog, channels: Channels) -> np.ndarray:
    """Q_J / scale² of the drive's channels; 0 for a channel the drive has no recording of."""
    q = np.array([0.0 if recorded(drive, c) is None else c.weight for c in channels])
    if drive.cost_scale is None:
        return q
    return q / np.asarray(drive.cost_scale, dtype=float) ** 2


def residuals(states: np.ndarray, drive: DriveLog, channels: Channels) -> np.ndarray:
    """√(Q_J / scale²) (xₜ − C y_d,ₜ) for every sample, flattened, so that J = ‖r‖²."""
    root = np.sqrt(channel_weights(drive, channels))
    return ((states - measured(drive, channels)) * root).ravel()


def tracking_cost(states: np.ndarray, drive: DriveLog, channels: Channels) -> float:
    r = residuals(states, drive, channels)
    return float(r @ r)


DEVIATIONS = ("d", "theta", "kappa")  # the paper's Table II; every component has these series


def deviations(states: np.ndarray, drive: DriveLog, series: Mapping[str, int]) -> dict[str, float]:
    """Σ Δd², Σ Δθ², Σ Δκ² (unscaled), from the component's named series of the states."""
    out = {}
    for name in DEVIATIONS:
        err = states[:, series[name]] - getattr(drive, name)
        out[name] = float(np.sum(err * err))
    return out


def channel_costs(states: np.ndarray, drive: DriveLog, channels: Channels) -> dict[str, float]:
    """Each channel's part of J (scaled), summing to J."""
    err = states - measured(drive, channels)
    parts = np.sum(err * err, axis=0) * channel_weights(drive, channels)
    names = [c.name for c in channels]
    return dict(zip(names, parts.astype(float).tolist(), strict=True))


def channel_shares(
    runs: Sequence[tuple[np.ndarray, DriveLog]], channels: Channels
) -> dict[str, float]:
    """Each channel's share of J summed over (states, drive) pairs, 0…1."""
    totals = dict.fromkeys((c.name for c in channels), 0.0)
    for states, drive in runs:
        for name, part in channel_costs(states, drive, channels).items():
            totals[name] += part
    whole = sum(totals.values())
    return {name: (part / whole if whole > 0 else float("nan")) for name, part in totals.items()}
