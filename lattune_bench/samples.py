"""The two sample drive logs shipped in ``sample_logs/``, built deterministically from seeds.

``test_track`` is a demonstration in the shape of the paper's: a straight, a wide
right curve at about 90 km/h, braking to about 60 km/h, a tight left curve. It
starts 0.8 m left of the line, leaving the pit lane, and the driver merges over
about 5 s. That merge is where the weights show: a planner that tracks a
followable reference does so with almost any weights, so the steady curves
(where the driver cuts inside) cost the same for every weight set, while how
fast the planner closes an offset is exactly what its weights decide. It
is driven by a human-like preview driver that is deliberately *not* the
planner (it aims at a point ahead, cuts curves toward the inside and steers
with a delay and a lag), so no weights reproduce it exactly: what a tuner
reaches on it is measured against a real gap between a human and the MPC.

``planted`` is the planner itself driving known weights on another road (an
S-curve chicane, accelerating, sampled at 10 Hz): a tuner started from p₀ should
come back to the planted weights' cost, which is an end-to-end check of the
whole tool chain.

Both are pure functions of their seed; recorded channels are rounded to a
sensor resolution so that last-bit differences between BLAS or qpOASES builds
cannot change the bytes of the files.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.model import discretize
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.io import drive_from_arrays, write_drive_log
from lattune_core.reference import ReferencePath
from lattune_core.sim import Simulation

TEST_TRACK_SEED = 20240914
PLANTED_SEED = 20240915
# Well away from p₀ in ratio, not just in scale (the MPC ignores a common factor):
# relative to w_d they are [1, 10, 0.1, 100, 0.01] against p₀'s
# [1, 0.16, 0.16, 0.0087, 6.6e-7], a planner that trades position for smoothness.
PLANTED_WEIGHTS = np.array([0.05, 0.5, 0.005, 5.0, 5e-4])

VEHICLE = "synthetic mid-size passenger car (lateral path-coordinate model)"
# Decimals kept on s, v, d, θ, κ: far below the noise, far above last-bit jitter.
_DECIMALS = {"s": 4, "v": 6, "d": 5, "theta": 7, "kappa": 8}


def clothoid_road(segments: Sequence[tuple[float, float]], *, ds: float = 1.0) -> ReferencePath:
    """A road from (length m, curvature at its end 1/m) pieces, starting straight.

    Curvature runs linearly within each piece, so one form covers straights and
    arcs (end = start) and clothoid transitions (end ≠ start). Lengths must be
    multiples of ``ds``: then every knot of κ_r is a grid point, κ_r is exact and
    the trapezoid rule gives the exact θ_r = ∫κ_r ds at the grid points.
    """
    knots_s = np.concatenate([[0.0], np.cumsum([length for length, _ in segments])])
    knots_k = np.concatenate([[0.0], [kappa for _, kappa in segments]])
    n = round(knots_s[-1] / ds)
    s = ds * np.arange(n + 1)
    kappa = np.interp(s, knots_s, knots_k)
    theta = np.concatenate([[0.0], np.cumsum(ds * (kappa[1:] + kappa[:-1]) / 2)])
    return ReferencePath(s=s, theta=theta, kappa=kappa)


def speed_profile(
    t: np.ndarray, v0: float, changes: Sequence[tuple[float, float, float]]
) -> np.ndarray:
    """v(t) from v0 through (start s, duration s, new speed m/s) ramps.

    Each ramp is a cubic smoothstep: acceleration starts and ends at zero and
    peaks at 1.5 Δv / duration. Polynomials only, so the result is the same on
    every platform.
    """
    v = np.full_like(t, v0)
    previous = v0
    for start, duration, target in changes:
        x = np.clip((t - start) / duration, 0.0, 1.0)
        v = v + (target - previous) * x * x * (3.0 - 2.0 * x)
        previous = target
    return v


def _integrate(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Arc length s(t) = ∫v dt by the trapezoid rule, from s = 0."""
    return np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])


@dataclass(frozen=True)
class PreviewDriver:
    """A human-like steering model that differs from the MPC in structure.

    It looks one point ahead (``preview_time`` · v) and picks the constant
    curvature that would put it on its chosen line there; the chosen line cuts
    toward the inside by ``cut_gain`` metres per m/s² of the road's lateral
    acceleration at that point, and weaves slowly about it (an Ornstein–Uhlenbeck
    offset of ``weave_sigma`` m, ``weave_time`` s). The command reaches the
    vehicle's curvature after ``reaction_time`` and through a second-order
    steering lag (``steer_frequency`` rad/s, ``steer_damping``).
    """

    preview_time: float = 1.2
    cut_gain: float = 0.095
    reaction_time: float = 0.2
    steer_frequency: float = 5.0
    steer_damping: float = 0.8
    weave_sigma: float = 0.04
    weave_time: float = 4.0
    start_offset: float = 0.0
    merge_time: float = 1.0

    def metadata(self) -> dict[str, str]:
        return {f"driver_{name}": repr(value) for name, value in asdict(self).items()}

    def drive(
        self,
        reference: ReferencePath,
        t: np.ndarray,
        s: np.ndarray,
        v: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """States [d, θ, κ, κ̇] on the fine time grid ``t`` (uniform), starting on the road.

        The vehicle is the planner's own lateral model, stepped with its exact
        discretisation; only the controller differs.
        """
        h = float(t[1] - t[0])
        delay = round(self.reaction_time / h)
        theta0, kappa0, _ = reference.sample(s[:1])
        # Reference heading at mid-step: exact over a step of a straight or an arc.
        theta_mid, _, _ = reference.sample((s[1:] + s[:-1]) / 2)
        weave = np.zeros(len(t))
        decay = np.exp(-h / self.weave_time)
        kick = self.weave_sigma * np.sqrt(1.0 - decay * decay) * rng.standard_normal(len(t))
        for i in range(1, len(t)):
            weave[i] = decay * weave[i - 1] + kick[i]
        x = np.array([self.start_offset, theta0[0], kappa0[0], 0.0])
        # A human merges from a start offset gently, along a smoothstep over merge_time.
        ramp = np.clip((t - t[0]) / self.merge_time, 0.0, 1.0)
        merge = self.start_offset * (1.0 - ramp * ramp * (3.0 - 2.0 * ramp))
        states = np.empty((len(t), 4))
        commands = np.empty(len(t))
        ahead = np.linspace(0.0, 1.0, 9)
        w, zeta = self.steer_frequency, self.steer_damping
        for i in range(len(t)):
            states[i] = x
            preview = self.preview_time * v[i]
            theta_ahead, kappa_ahead, _ = reference.sample(s[i] + preview * ahead)
            # Offset at the preview point if the vehicle went on straight with its heading.
            heading_gap = x[1] - theta_ahead
            straight = x[0] + preview * np.mean((heading_gap[1:] + heading_gap[:-1]) / 2)
            target = self.cut_gain * v[i] ** 2 * kappa_ahead[-1] + weave[i] + merge[i]
            commands[i] = 2.0 * (target - straight) / preview**2
            wanted = commands[max(i - delay, 0)]
            u = w * w * (wanted - x[2]) - 2.0 * zeta * w * x[3]
            if i + 1 < len(t):
                a, b, e = discretize(float(v[i]), h)
                x = a @ x + b * u + e * theta_mid[i]
        return states


@dataclass(frozen=True)
class SensorNoise:
    """Production-sensor error on d, θ, κ: white noise plus a slow AR(1) bias (``drift_time`` s)."""

    white: tuple[float, float, float]
    drift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_time: float = 1.0

    def sample(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Errors (n×3) at sample times ``t``."""
        n = len(t)
        white = rng.standard_normal((n, 3)) * np.array(self.white)
        decay = np.exp(-np.diff(t) / self.drift_time)
        kick = rng.standard_normal((n, 3)) * np.array(self.drift)
        drift = np.empty((n, 3))
        drift[0] = kick[0]
        for k in range(1, n):
            drift[k] = decay[k - 1] * drift[k - 1] + np.sqrt(1.0 - decay[k - 1] ** 2) * kick[k]
        return white + drift

    def metadata(self) -> dict[str, str]:
        return {
            "noise_white_d_theta_kappa": repr(self.white),
            "noise_drift_d_theta_kappa": repr(self.drift),
            "noise_drift_time": repr(self.drift_time),
        }


def _recorded(
    t: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    measured: np.ndarray,
    reference: ReferencePath,
    metadata: dict[str, str],
) -> DriveLog:
    """The drive log as a sensor would record it, rounded to ``_DECIMALS``."""
    channels = {
        "s": s,
        "v": v,
        "d": measured[:, 0],
        "theta": measured[:, 1],
        "kappa": measured[:, 2],
    }
    rounded = {name: np.round(values, _DECIMALS[name]) for name, values in channels.items()}
    return drive_from_arrays(t, reference=reference, metadata=metadata, **rounded)


TEST_TRACK_ROAD: tuple[tuple[float, float], ...] = (
    (400.0, 0.0),
    (100.0, -1.0 / 275.0),
    (450.0, -1.0 / 275.0),
    (100.0, 0.0),
    (250.0, 0.0),
    (40.0, 1.0 / 60.0),
    (100.0, 1.0 / 60.0),
    (40.0, 0.0),
    (320.0, 0.0),
)
TEST_TRACK_SPEED: tuple[float, tuple[tuple[float, float, float], ...]] = (
    25.0,
    ((43.0, 8.0, 50.0 / 3.0),),
)
TEST_TRACK_SAMPLES = 940
TEST_TRACK_DT = 0.08
TEST_TRACK_SUBSTEPS = 8
TEST_TRACK_DRIVER = PreviewDriver(start_offset=0.8, merge_time=5.0)
TEST_TRACK_NOISE = SensorNoise(
    white=(0.025, 0.0015, 1e-4), drift=(0.01, 0.0005, 2e-5), drift_time=2.0
)


def build_test_track(seed: int = TEST_TRACK_SEED) -> DriveLog:
    """The paper-like demonstration by :class:`PreviewDriver` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    reference = clothoid_road(TEST_TRACK_ROAD)
    n_fine = (TEST_TRACK_SAMPLES - 1) * TEST_TRACK_SUBSTEPS + 1
    t_fine = np.arange(n_fine) * (TEST_TRACK_DT / TEST_TRACK_SUBSTEPS)
    v_fine = speed_profile(t_fine, *TEST_TRACK_SPEED)
    s_fine = _integrate(t_fine, v_fine)
    states = TEST_TRACK_DRIVER.drive(reference, t_fine, s_fine, v_fine, rng)
    pick = slice(None, None, TEST_TRACK_SUBSTEPS)
    t = np.arange(TEST_TRACK_SAMPLES) * TEST_TRACK_DT
    measured = states[pick, :3] + TEST_TRACK_NOISE.sample(t, rng)
    metadata = {
        "vehicle": VEHICLE,
        "track": "test track: leaving the pit lane 0.8 m left of the line, straight, right curve "
        "R 275 m at 90 km/h, braking to 60 km/h, left curve R 60 m (clothoid transitions)",
        "driver": "synthetic human-like preview driver (look-ahead point, curve cutting, "
        "reaction delay, steering lag, slow weave); not the MPC planner",
        "generator": "lattune_bench.samples",
        "seed": str(seed),
        **TEST_TRACK_DRIVER.metadata(),
        **TEST_TRACK_NOISE.metadata(),
    }
    return _recorded(t, s_fine[pick], v_fine[pick], measured, reference, metadata)


PLANTED_ROAD: tuple[tuple[float, float], ...] = (
    (120.0, 0.0),
    (40.0, 1.0 / 120.0),
    (80.0, 1.0 / 120.0),
    (60.0, -1.0 / 100.0),
    (80.0, -1.0 / 100.0),
    (60.0, 1.0 / 150.0),
    (100.0, 1.0 / 150.0),
    (50.0, 0.0),
    (100.0, 0.0),
    (50.0, -1.0 / 90.0),
    (60.0, -1.0 / 90.0),
    (50.0, 0.0),
    (250.0, 0.0),
)
PLANTED_SPEED: tuple[float, tuple[tuple[float, float, float], ...]] = (
    14.0,
    ((8.0, 10.0, 20.0), (32.0, 6.0, 17.0)),
)
PLANTED_SAMPLES = 500
PLANTED_DT = 0.1
PLANTED_OFFSET = 0.5
PLANTED_NOISE = SensorNoise(white=(0.005, 0.0005, 3e-5))


def planted_drive(
    reference: ReferencePath,
    t: np.ndarray,
    speed: tuple[float, Sequence[tuple[float, float, float]]],
    offset: float,
    weights: np.ndarray,
    noise: SensorNoise,
    rng: np.random.Generator,
    *,
    backend: str = "casadi",
    sim: Simulation | None = None,
) -> tuple[DriveLog, np.ndarray]:
    """The planner with ``weights`` (θ of ``sim``: default planner settings, ideal plant,
    constant weights) driving ``reference`` from ``offset`` m left of it, and the sensor
    noise of ``noise`` on what it records; also the noise-free states."""
    v = np.round(speed_profile(t, *speed), _DECIMALS["v"])
    s = np.round(_integrate(t, v), _DECIMALS["s"])
    theta_r, kappa_r, _ = reference.sample(s)
    # The closed loop reads only the first sample (its initial state) and s, v.
    start = np.column_stack([np.zeros_like(t), theta_r, kappa_r])
    start[0, 0] = offset
    noise_free = _recorded(t, s, v, start, reference, {})
    run = closed_loop(noise_free, sim or PlannerSettings(), weights, backend=backend)
    if run.failure is not None:
        raise RuntimeError(f"planted drive: the planner failed at {run.failure}")
    measured = run.states[:, :3] + noise.sample(t, rng)
    return _recorded(t, s, v, measured, reference, {}), run.states


def _planted_metadata(seed: int, track: str, offset: float, weights: np.ndarray) -> dict[str, str]:
    return {
        "vehicle": VEHICLE,
        "track": track,
        "driver": "the lattune MPC planner itself with planted weights (default planner settings)",
        "generator": "lattune_bench.samples",
        "seed": str(seed),
        "planted_initial_offset_d": repr(offset),
        **{
            f"planted_{name}": repr(float(w)) for name, w in zip(WEIGHT_NAMES, weights, strict=True)
        },
        **PLANTED_NOISE.metadata(),
    }


def build_planted(seed: int = PLANTED_SEED) -> DriveLog:
    """The planner driving :data:`PLANTED_WEIGHTS` from ``PLANTED_OFFSET`` m left of the road."""
    rng = np.random.default_rng(seed)
    t = np.arange(PLANTED_SAMPLES) * PLANTED_DT
    drive, _ = planted_drive(
        clothoid_road(PLANTED_ROAD),
        t,
        PLANTED_SPEED,
        PLANTED_OFFSET,
        PLANTED_WEIGHTS,
        PLANTED_NOISE,
        rng,
    )
    track = (
        "S-curve chicane: R 120 m left, R 100 m right, R 150 m left, R 90 m right "
        "(clothoid transitions), 50 to 72 km/h"
    )
    return dataclasses.replace(
        drive, metadata=_planted_metadata(seed, track, PLANTED_OFFSET, PLANTED_WEIGHTS)
    )


def random_road(rng: np.random.Generator, length: float) -> ReferencePath:
    """Straights and arcs (R 80…400 m, either side) joined by 40 m clothoids, ``length`` m on."""
    pieces: list[tuple[float, float]] = [(60.0, 0.0)]
    while sum(p[0] for p in pieces) < length:
        kappa = float(rng.choice([-1.0, 1.0]) / rng.uniform(80.0, 400.0))
        arc, straight = float(rng.integers(40, 120)), float(rng.integers(30, 150))
        pieces += [(40.0, kappa), (arc, kappa), (40.0, 0.0), (straight, 0.0)]
    return clothoid_road(pieces)


def build_planted_campaign(
    n_drives: int = 3,
    duration_s: float = 60.0,
    seed: int = PLANTED_SEED,
    weights: np.ndarray = PLANTED_WEIGHTS,
    *,
    backend: str = "fast",
) -> list[DriveLog]:
    """``n_drives`` drives of the planner with one weight set, each on its own random road at
    its own speeds (36…80 km/h) from its own offset, with the planted log's sensor noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration_s / PLANTED_DT) + 1) * PLANTED_DT
    drives = []
    for i in range(n_drives):
        v0, v1 = rng.uniform(10.0, 22.0, size=2)
        speed = (float(v0), ((float(rng.uniform(5.0, 0.5 * duration_s)), 8.0, float(v1)),))
        offset = float(rng.uniform(-0.6, 0.6))
        road = random_road(rng, max(v0, v1) * duration_s + 250.0)
        drive, _ = planted_drive(
            road, t, speed, offset, weights, PLANTED_NOISE, rng, backend=backend
        )
        metadata = _planted_metadata(seed, f"random road {i + 1} of {n_drives}", offset, weights)
        drives.append(dataclasses.replace(drive, metadata=metadata))
    return drives


SAMPLE_LOGS: dict[str, Callable[[], DriveLog]] = {
    "test_track.mcap": build_test_track,
    "planted.mcap": build_planted,
}


def write_sample_logs(out_dir: str | os.PathLike[str]) -> list[Path]:
    """Build every sample log and write it into ``out_dir`` (created if missing)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, build in SAMPLE_LOGS.items():
        write_drive_log(out / name, build())
        written.append(out / name)
    return written


CAMPAIGN_DAYS = 3  # groups of the example campaign, two drives each; the last one validates
CAMPAIGN_SEED = 20261215


def write_planted_campaign(
    out_dir: str | os.PathLike[str], duration_s: float = 60.0, seed: int = CAMPAIGN_SEED
) -> Path:
    """The example campaign: six planted drives on random roads, two per day, and a
    ``manifest.toml`` giving each its day as group and the last day the validation role."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    drives = build_planted_campaign(2 * CAMPAIGN_DAYS, duration_s, seed)
    lines = []
    for i, drive in enumerate(drives):
        day = i // 2 + 1
        name = f"day{day}_drive{i % 2 + 1}.mcap"
        write_drive_log(out / name, drive)
        role = "validation" if day == CAMPAIGN_DAYS else "train"
        lines.append(f'[[drive]]\npath = "{name}"\ngroup = "day{day}"\nrole = "{role}"\n')
    manifest = out / "manifest.toml"
    manifest.write_text("\n".join(lines))
    return manifest
