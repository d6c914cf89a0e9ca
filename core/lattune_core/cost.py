"""The tuning cost J: how far the closed loop drives from the recording, channel by channel.

J(p) = Σₜ (xₜ − C y_d,ₜ)ᵀ Q_J (xₜ − C y_d,ₜ), y_d = [d, θ, κ] recorded,
C y_d = [d, θ, κ, 0], Q_J = diag(1, 1, 1, 1e−8) / scale²: the tiny weight on κ̇
keeps the unmeasured state from drifting without letting it matter. The paper
sums the channels in their own units (every scale 1), so on the test track Δd²
is 99.96 % of J and κ plays no part; :class:`CostScales` divides each channel by
a scale, given or estimated from the recording's noise (``scale = "noise"``).
A drive carries its scales (``DriveLog.cost_scale``), so every backend,
evaluator and tuner weighs it the same way.

Those are the paper planner's channels; each component declares its own
(:class:`~.components.CostChannel`: name, Q_J weight, the recorded field it is
compared with), and every function here takes them, the paper's by default.
Autoware's MPC has d, θ, κ and the steering angle δ against the steering report,
a channel that weighs 0 on a drive without one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .components import PAPER_CHANNELS, CostChannel
from .drive import DriveLog
from .errors import ConfigError

Channels = Sequence[CostChannel]
Q_J = np.array([c.weight for c in PAPER_CHANNELS])
_SQRT_QJ = np.sqrt(Q_J)
CHANNELS = tuple(c.name for c in PAPER_CHANNELS)
# channels whose scale "noise" estimates from the recording (κ̇ is not recorded)
_NOISY = ("d", "theta", "kappa", "steer")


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
    steer: float = field(default=1.0, metadata={"help": "rad: the scale of Δδ (autoware_mpc)"})
    steering: Literal["auto", "on", "off"] = field(
        default="auto",
        metadata={
            "help": "autoware_mpc's steering channel: auto (where a drive has a steering "
            "report), on (every drive must have one), off"
        },
    )
    weighting: Literal["samples", "time"] = field(
        default="samples",
        metadata={"help": "a campaign's J counts each drive by its samples, or by its duration"},
    )

    def __post_init__(self) -> None:
        for name in (*CHANNELS, "steer"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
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

    @property
    def paper(self) -> bool:
        """Every scale 1 and every channel on: the drives need no scales."""
        ones = all(getattr(self, n) == 1.0 for n in (*CHANNELS, "steer"))
        return self.scale == "given" and ones and self.steering == "auto"

    def keys(self, channels: Channels = PAPER_CHANNELS) -> tuple[str, ...]:
        """The ``[cost]`` keys that apply to a component with ``channels``, in order."""
        mine = {key for c in channels for key in c.keys}
        return tuple(f.name for f in dataclasses.fields(self) if f.name in mine or f.name in (
            "scale", "weighting"))  # fmt: skip

    def for_drive(self, drive: DriveLog, channels: Channels = PAPER_CHANNELS) -> tuple[float, ...]:
        """The scale of each channel for ``drive``: given, or its estimated noise for the
        recorded ones (d, θ, κ, δ); inf switches the steering channel off."""
        out = []
        for channel in channels:
            scale = float(getattr(self, channel.name))
            if channel.name == "steer":
                if self.steering == "off":
                    scale = float("inf")
                elif self.steering == "on" and drive.steer is None:
                    raise ConfigError(
                        f"{drive.source or 'a drive'}: has no steering report "
                        "(/vehicle/status/steering_status), which the steering channel "
                        '([cost] steering = "on") compares with; set steering = "auto" or "off"'
                    )
            if self.scale == "noise" and channel.name in _NOISY and scale != float("inf"):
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
    drives: Sequence[DriveLog], scales: CostScales, channels: Channels = PAPER_CHANNELS
) -> list[DriveLog]:
    """The drives carrying ``scales`` (the paper's: as they are)."""
    if scales.paper:
        return list(drives)
    return [dataclasses.replace(d, cost_scale=scales.for_drive(d, channels)) for d in drives]


def weighted(drive: DriveLog, weight: float, channels: Channels = PAPER_CHANNELS) -> DriveLog:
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


def measured(drive: DriveLog, channels: Channels = PAPER_CHANNELS) -> np.ndarray:
    """C y_d: each channel's recorded values per sample (n × channels; 0 where missing)."""
    if channels is PAPER_CHANNELS:
        return drive.measured_states()
    columns = [recorded(drive, c) for c in channels]
    return np.column_stack([np.zeros_like(drive.d) if c is None else c for c in columns])


def channel_weights(drive: DriveLog, channels: Channels = PAPER_CHANNELS) -> np.ndarray:
    """Q_J / scale² of the drive's channels (the paper's Q_J without scales); 0 for a
    channel the drive has no recording of."""
    if channels is PAPER_CHANNELS:
        q = Q_J
    else:
        q = np.array([0.0 if recorded(drive, c) is None else c.weight for c in channels])
    if drive.cost_scale is None:
        return q
    return q / np.asarray(drive.cost_scale, dtype=float) ** 2


def residuals(
    states: np.ndarray, drive: DriveLog, channels: Channels = PAPER_CHANNELS
) -> np.ndarray:
    """√(Q_J / scale²) (xₜ − C y_d,ₜ) for every sample, flattened, so that J = ‖r‖²."""
    if channels is PAPER_CHANNELS and drive.cost_scale is None:
        root = _SQRT_QJ
    else:
        root = np.sqrt(channel_weights(drive, channels))
    return ((states - measured(drive, channels)) * root).ravel()


def tracking_cost(
    states: np.ndarray, drive: DriveLog, channels: Channels = PAPER_CHANNELS
) -> float:
    r = residuals(states, drive, channels)
    return float(r @ r)


def deviations(
    states: np.ndarray, drive: DriveLog, channels: Channels = PAPER_CHANNELS
) -> dict[str, float]:
    """Σ Δd², Σ Δθ², Σ Δκ², as in the paper's Table II (unscaled)."""
    err = states[:, :3] - measured(drive, channels)[:, :3]
    sq = np.sum(err * err, axis=0)
    return {"d": float(sq[0]), "theta": float(sq[1]), "kappa": float(sq[2])}


def channel_costs(
    states: np.ndarray, drive: DriveLog, channels: Channels = PAPER_CHANNELS
) -> dict[str, float]:
    """Each channel's part of J (scaled), summing to J."""
    err = states - measured(drive, channels)
    parts = np.sum(err * err, axis=0) * channel_weights(drive, channels)
    names = [c.name for c in channels]
    return dict(zip(names, parts.astype(float).tolist(), strict=True))


def channel_shares(
    runs: Sequence[tuple[np.ndarray, DriveLog]], channels: Channels = PAPER_CHANNELS
) -> dict[str, float]:
    """Each channel's share of J summed over (states, drive) pairs, 0…1."""
    totals = dict.fromkeys((c.name for c in channels), 0.0)
    for states, drive in runs:
        for name, part in channel_costs(states, drive, channels).items():
            totals[name] += part
    whole = sum(totals.values())
    return {name: (part / whole if whole > 0 else float("nan")) for name, part in totals.items()}
