"""A drive the Stanley controller itself drove with planted gains, to tune them back.

The road is an S of clothoids and arcs (radius 50 m, then 67 m the other way), the car
accelerates from 8 to 14 m/s and starts 0.6 m left of the line, so that how fast it
closes the offset and how it takes the curves is what the gains decide. The recording is
the closed loop with :data:`PLANTED` plus white sensor noise (seeded), rounded to a
sensor's resolution: a tuner started from the defaults should come back to the planted
gains' cost, the noise's. ``python -m lattune_stanley.planted OUT.mcap`` writes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lattune_core.drive import DriveLog
from lattune_core.io import drive_from_arrays, write_drive_log
from lattune_core.reference import ReferencePath

from .controller import Actuator, stanley_loop
from .settings import GAIN_NAMES, StanleySettings

PLANTED = np.array([2.5, 1.0, 0.4])  # k, k_soft (held), k_yaw: p₀ is [1, 1, 0.1]
SEED = 20261225
NOISE = {"d": 0.02, "theta": 0.002, "kappa": 2e-4}  # σ of the recorded channels
DECIMALS = {"s": 4, "v": 6, "d": 5, "theta": 7, "kappa": 8}
# (length m, curvature at the piece's end 1/m), κ linear within each piece
ROAD = ((40.0, 0.0), (40.0, 0.02), (60.0, 0.02), (60.0, -0.015), (50.0, -0.015),
        (40.0, 0.0), (100.0, 0.0))  # fmt: skip


def road(ds: float = 1.0) -> ReferencePath:
    """The reference: κ_r piecewise linear on a grid of ``ds``, θ_r its exact integral."""
    knots_s = np.concatenate([[0.0], np.cumsum([length for length, _ in ROAD])])
    knots_k = np.concatenate([[0.0], [kappa for _, kappa in ROAD]])
    s = ds * np.arange(round(knots_s[-1] / ds) + 1)
    kappa = np.interp(s, knots_s, knots_k)
    theta = np.concatenate([[0.0], np.cumsum(ds * (kappa[1:] + kappa[:-1]) / 2)])
    return ReferencePath(s=s, theta=theta, kappa=kappa)


def planted_drive(seed: int = SEED, duration_s: float = 30.0, rate_hz: float = 10.0) -> DriveLog:
    """The recorded drive (see the module docstring); a pure function of ``seed``."""
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    ramp = np.clip((t - 5.0) / 15.0, 0.0, 1.0)
    v = 8.0 + 6.0 * ramp * ramp * (3.0 - 2.0 * ramp)  # smoothstep 8 → 14 m/s over 5…20 s
    s = np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    path = road()
    start = np.zeros_like(t)
    start[0] = 0.6
    driving = DriveLog(t, s, v, start, np.zeros_like(t), np.zeros_like(t), (path,),
                       np.zeros(len(t), dtype=int))  # fmt: skip
    settings = StanleySettings()
    actuator = Actuator(settings.steer_delay, settings.steer_tau, float("inf"))
    states, _ = stanley_loop(driving, settings, PLANTED, actuator)
    rng = np.random.default_rng(seed)
    recorded = {
        name: np.round(states[:, i] + rng.normal(0.0, NOISE[name], len(t)), DECIMALS[name])
        for i, name in enumerate(("d", "theta", "kappa"))
    }
    gains = ", ".join(f"{n} = {g:g}" for n, g in zip(GAIN_NAMES, PLANTED, strict=True))
    return drive_from_arrays(
        t, np.round(s, DECIMALS["s"]), np.round(v, DECIMALS["v"]), recorded["d"],
        recorded["theta"], recorded["kappa"], path,
        {"generator": "lattune_stanley.planted", "planted": gains, "seed": str(seed)},
    )  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the drive log to write (.mcap)")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args(argv)
    write_drive_log(args.out, planted_drive(args.seed))
    print(f"{args.out}: driven by the Stanley controller with planted gains")


if __name__ == "__main__":
    main()
