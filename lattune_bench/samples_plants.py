"""Sample drives of a planner whose weights change with speed, and of one behind a slow
actuator: the examples of the README's speed-schedule and delay-plant sections.

Both are the paper planner itself (as :mod:`.samples` plants its weights) with what
the constant-weight, ideal-plant case cannot express, so that tuning the right model
can be told from tuning the wrong one:

- :func:`build_scheduled_campaign`: three drives on random roads at 3–12, 10–20 and
  15–30 m/s of a planner with the speed schedule :data:`SCHEDULED_THETA` at the knots
  :data:`SCHEDULE_SPEEDS`, sensor noise σ = 1 cm, 1 mrad, 1e-5 1/m;
- :func:`build_delay_drive`: one drive through a ``delay_lag`` actuator
  (:data:`DELAY_PLANT`) of a planner with :data:`DELAY_WEIGHTS`.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from lattune_bench.samples import PLANTED_DT, SensorNoise, planted_drive, random_road
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.io import write_drive_log
from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_core.sim import Simulation

SCHEDULE_SPEEDS = (5.0, 15.0, 27.0)
# per weight, its value at each knot: the lateral error tight at low speed, curvature and
# its rate (comfort) at high speed, as Apollo's gain schedulers lower the lateral-error
# weight with speed
SCHEDULED_WEIGHTS = {
    "w_d": (5.0, 0.05, 0.002),
    "w_theta": (0.05, 0.5, 0.5),
    "w_kappa": (0.05, 0.5, 20.0),
    "w_kappa_dot": (0.03, 0.3, 5.0),
    "w_u": (2.26e-6, 2.26e-6, 2.26e-6),
}
SCHEDULED_THETA = np.array([v for name in WEIGHT_NAMES for v in SCHEDULED_WEIGHTS[name]])
SCHEDULED_SPEEDS_PER_DRIVE = ((3.0, 12.0), (10.0, 20.0), (15.0, 30.0))
SCHEDULED_NOISE = SensorNoise(white=(0.01, 0.001, 1e-5))
SCHEDULED_SEED = 20261221

DELAY_PLANT = Plant("delay_lag", delay_s=0.08, tau_s=0.1)
# soft enough for the planner to stay stable behind 0.08 s of dead time and a 0.1 s lag
DELAY_WEIGHTS = np.array([0.002, 0.05, 0.05, 0.05, 5e-4])
DELAY_NOISE = SensorNoise(white=(0.005, 0.0005, 3e-5))
DELAY_SEED = 20261222


def scheduled_simulation() -> Simulation:
    return Simulation(PlannerSettings(), schedule=Schedule(SCHEDULE_SPEEDS))


def _metadata(seed: int, track: str, names: tuple[str, ...], theta: np.ndarray,
              extra: dict[str, str]) -> dict[str, str]:  # fmt: skip
    return {
        "track": track,
        "driver": "the lattune MPC planner itself with planted parameters",
        "generator": "lattune_bench.samples_plants",
        "seed": str(seed),
        **{f"planted_{n}": repr(float(v)) for n, v in zip(names, theta, strict=True)},
        **extra,
    }


def build_scheduled_campaign(
    duration_s: float = 60.0, seed: int = SCHEDULED_SEED
) -> list[DriveLog]:
    """Three drives of the scheduled planner, each across its own speed range."""
    rng = np.random.default_rng(seed)
    sim = scheduled_simulation()
    t = np.arange(round(duration_s / PLANTED_DT) + 1) * PLANTED_DT
    drives = []
    for i, (v0, v1) in enumerate(SCHEDULED_SPEEDS_PER_DRIVE):
        speed = (v0, ((5.0, duration_s - 10.0, v1),))
        offset = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 1.5))
        road = random_road(rng, v1 * duration_s + 250.0)
        drive, _ = planted_drive(
            road, t, speed, offset, SCHEDULED_THETA, SCHEDULED_NOISE, rng, backend="fast",
            sim=sim,
        )  # fmt: skip
        track = f"random road {i + 1} of 3, {v0:g} to {v1:g} m/s"
        extra = {"schedule_speeds": repr(list(SCHEDULE_SPEEDS)), **SCHEDULED_NOISE.metadata()}
        metadata = _metadata(seed, track, sim.parameter_names, SCHEDULED_THETA, extra)
        drives.append(dataclasses.replace(drive, metadata=metadata))
    return drives


def build_delay_drive(duration_s: float = 90.0, seed: int = DELAY_SEED) -> DriveLog:
    """One drive of the planner behind :data:`DELAY_PLANT`, 12 to 22 m/s.

    90 s, because the dead time and the lag act alike on a slow command and only
    the drive's faster corrections tell them apart: on the first 60 s of this road
    (gentle curves) the Fisher information gives T_d and τ standard errors of 6.5 %
    each, correlated −0.999; the tighter curve after 60 s brings them to 0.9 % and
    0.7 % (noise-weighted), so that tuning both recovers them.
    """
    rng = np.random.default_rng(seed)
    sim = Simulation(PlannerSettings(), DELAY_PLANT)
    t = np.arange(round(duration_s / PLANTED_DT) + 1) * PLANTED_DT
    road = random_road(rng, 22.0 * duration_s + 250.0)
    drive, _ = planted_drive(
        road, t, (12.0, ((10.0, 30.0, 22.0),)), 0.4, DELAY_WEIGHTS, DELAY_NOISE, rng,
        backend="fast", sim=sim,
    )  # fmt: skip
    extra = {
        "planted_plant": "delay_lag",
        "planted_delay_s": repr(DELAY_PLANT.delay_s),
        "planted_tau_s": repr(DELAY_PLANT.tau_s),
        **DELAY_NOISE.metadata(),
    }
    metadata = _metadata(seed, "random road, 12 to 22 m/s", WEIGHT_NAMES, DELAY_WEIGHTS, extra)
    return dataclasses.replace(drive, metadata=metadata)


def write_plant_samples(out_dir: str | os.PathLike[str]) -> list[Path]:
    """``scheduled/`` (three drives and a manifest) and ``delay_drive.mcap`` in ``out_dir``."""
    out = Path(out_dir)
    folder = out / "scheduled"
    folder.mkdir(parents=True, exist_ok=True)
    written, lines = [], []
    for i, drive in enumerate(build_scheduled_campaign()):
        name = f"speed{i + 1}.mcap"
        write_drive_log(folder / name, drive)
        lines.append(f'[[drive]]\npath = "{name}"\ngroup = "{name[:-5]}"\nrole = "train"\n')
        written.append(folder / name)
    (folder / "manifest.toml").write_text("\n".join(lines))
    write_drive_log(out / "delay_drive.mcap", build_delay_drive())
    return [*written, folder / "manifest.toml", out / "delay_drive.mcap"]
