"""Simultaneous state and weight estimation with FilterPy's unscented Kalman filter.

The filter's state is [x, p̃] (x = [d, θ, κ, κ̇]); the weights are constant in
the process model and the state moves by one closed-loop planner step with them.
Measurements are C y_d = [d, θ, κ, 0]. Behind a ``delay_lag`` plant x is
[d, θ, κ_p, κ̇_p, κ_a, κ̇_a]: the plan's curvature and rate (which the planner
stitches from) and the vehicle's; the step is the planner's QP and the plant's
map of that step, whose delayed commands from earlier samples are the filter's
own mean commands (the unscented mean of the sigma points' [κ_p, κ̇_p, u] at each
sample), and the measurements are d, θ, κ_a and κ̇_a = 0. Process noise Q_e = blkdiag(Q_J, μ_e I),
measurement noise R_e, initial covariance P₀. The weight estimate is evaluated
by full closed-loop runs at ``checkpoints`` points of each pass; the best is kept.
Between two checkpoints the filter runs where the drive lives (:func:`filter_samples`
through the evaluator), so on a cluster only its state travels.

Sigma points are Merwe's scaled points; the paper does not give their
parameters. With α = 1 (spread √n σ) one pass over the test track takes the
weights from J = 51.9 to 36.4; with α = 0.1 the parameter sigma points sit so
close together that a single 80 ms step cannot tell them apart and the weights
do not move.
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..backends import Backend
from ..components.plants import IDEAL, PlantData
from ..cost import Q_J
from ..drive import DriveLog
from ..errors import ConfigError
from ..evaluate import StopCheck
from ..problem import FreeWeights
from ..sim import Simulation, Stopped, held_heading, initial_state
from ..tuning import Status, TuningSession, register_tuner

if TYPE_CHECKING:
    from filterpy.kalman import MerweScaledSigmaPoints


@dataclass(frozen=True)
class UnscentedKalmanOptions:
    passes: int = field(default=1, metadata={"help": "passes of the filter over the drive(s)"})
    mu_e: float = field(
        default=1e-8, metadata={"help": "μ_e: process noise of the weights (how fast they move)"}
    )
    r_e: tuple[float, float, float, float] = field(
        default=(0.0052, 0.0052, 0.0039, 0.0001),
        metadata={"help": "R_e: measurement noise variances of d, θ, κ, κ̇"},
    )
    p0: float = field(default=1.0, metadata={"help": "P₀: initial covariance (times I)"})
    alpha: float = field(
        default=1.0, metadata={"help": "α: spread of Merwe's sigma points (1: √n σ)"}
    )
    beta: float = field(
        default=2.0, metadata={"help": "β: prior knowledge of the distribution (2: Gaussian)"}
    )
    kappa: float = field(default=0.0, metadata={"help": "κ: secondary sigma-point scaling"})
    checkpoints: int = field(
        default=10, metadata={"help": "full closed-loop evaluations of the estimate per pass"}
    )

    def __post_init__(self) -> None:
        if self.passes < 1 or self.checkpoints < 1:
            raise ValueError("passes and checkpoints must be at least 1")
        if not (self.mu_e > 0 and self.p0 > 0 and self.alpha > 0):
            raise ValueError("mu_e, p0 and alpha must be positive")
        if len(self.r_e) != 4 or min(self.r_e) <= 0:
            raise ValueError("r_e needs 4 positive variances: d, theta, kappa, kappa_dot")


class _BatchedUKF:
    """The unscented Kalman filter's predict and update, as FilterPy's
    ``UnscentedKalmanFilter`` does them, with the process model applied to all sigma
    points at once; built on FilterPy's public sigma points and unscented transform
    (FilterPy, and the SciPy it loads, imported on first use as every tuner's library)."""

    def __init__(self, points: MerweScaledSigmaPoints, fx: Callable[..., np.ndarray]) -> None:
        from filterpy.kalman import unscented_transform

        self.transform = unscented_transform
        self.points, self.fx = points, fx
        self.x = np.zeros(points.n)
        self.P = np.eye(points.n)
        self.Q = np.eye(points.n)
        self.R = np.eye(4)
        self.sigmas_f = np.zeros((points.num_sigmas(), points.n))

    def predict(self, **fx_args: Any) -> None:
        """Sigma points through the process model; prior x, P; sigma points of the prior."""
        sigmas = self.fx(self.points.sigma_points(self.x, self.P), **fx_args)
        self.x, self.P = self.transform(sigmas, self.points.Wm, self.points.Wc, self.Q)
        self.sigmas_f = self.points.sigma_points(self.x, self.P)

    def update(self, z: np.ndarray, measured: np.ndarray) -> None:
        """Measurement h(x) = x[measured]: the Kalman gain from the sigma points'
        cross-covariance."""
        wm, wc = self.points.Wm, self.points.Wc
        sigmas_h = self.sigmas_f[:, measured]
        zp, s = self.transform(sigmas_h, wm, wc, self.R)
        pxz = ((self.sigmas_f - self.x) * wc[:, None]).T @ (sigmas_h - zp)
        gain = pxz @ np.linalg.inv(s)
        self.x = self.x + gain @ (z - zp)
        self.P = self.P - gain @ s @ gain.T


@dataclass(frozen=True)
class FilterSegment:
    """The filter's state before (or after) a stretch of samples, and what it needs."""

    x: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    sigma_failures: int = 0
    failed_at: int | None = None  # the sample where the covariance lost positive definiteness
    # behind a delay_lag plant: the filter's mean command [κ_p, κ̇_p, u] at each sample so far
    commands: np.ndarray | None = None


def vehicle_states(sim: Simulation) -> int:
    """How many of the filter's states are the vehicle's (before p̃)."""
    return 4 if sim.plant.ideal else 6


def _measured(sim: Simulation) -> np.ndarray:
    """Which filter states the measurements C y_d = [d, θ, κ, 0] see."""
    return np.arange(4) if sim.plant.ideal else np.array([0, 1, 4, 5])


_MAPS: weakref.WeakKeyDictionary[DriveLog, dict[Simulation, PlantData]] = (
    weakref.WeakKeyDictionary()
)


def _plant_maps(drive: DriveLog, sim: Simulation) -> PlantData:
    """The delay_lag plant's per-step maps for ``drive`` (computed once per drive)."""
    known = _MAPS.setdefault(drive, {})
    if sim not in known:
        zs = np.array([held_heading(drive, sim.planner, k) for k in range(drive.n_samples - 1)])
        known[sim] = sim.plant.prepare(drive, zs)
    return known[sim]


def _delayed_step(
    backend: Backend,
    drive: DriveLog,
    sim: Simulation,
    k: int,
    x: np.ndarray,
    theta: np.ndarray,
    commands: np.ndarray,
    wm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Sigma points' [d, θ, κ_p, κ̇_p, κ_a, κ̇_a] at k+1 behind the delay_lag plant.

    The planner's QP is the ideal plant's step from [d, θ, κ_p, κ̇_p] (its model is
    the same; u from its κ̇_p⁺); the vehicle moves by the plant's map of step k, the
    commands it reaches back to being the filter's mean ones (``commands``, filled
    in here for sample k).
    """
    planner_x = x[:, :4]
    nxt, failed = backend.step(drive, dataclasses.replace(sim, plant=IDEAL), k, planner_x, theta)
    dt = float(drive.dt[k])
    u = (nxt[:, 3] - planner_x[:, 3]) / dt
    now = np.column_stack([planner_x[:, 2], planner_x[:, 3], u])
    commands[k] = wm @ now
    maps = _plant_maps(drive, sim)
    xi = x[:, [0, 1, 4, 5]]
    out = xi @ maps.f[k].T + maps.const[k]
    for lidx, j in enumerate(maps.src[k]):
        if j >= 0:
            out += (now if j == k else commands[j][None, :]) @ maps.g[k, lidx].T
    limit = maps.rate_limit * dt
    over = np.abs(out[:, 2] - xi[:, 2]) > limit
    if over.any():  # as plants.advance: κ_a moves by r·Δt, a ramp for θ and d
        sign = np.sign(out[over, 2] - xi[over, 2])
        y1 = xi[over, 2] + sign * limit
        v, z = float(drive.v[k]), held_heading(drive, sim.planner, k)
        out[over, 0] = (
            xi[over, 0] + dt * v * (xi[over, 1] - z) + v * v * dt * dt * (2 * xi[over, 2] + y1) / 6
        )
        out[over, 1] = xi[over, 1] + v * dt * (xi[over, 2] + y1) / 2
        out[over, 2], out[over, 3] = y1, sign * maps.rate_limit
    return np.column_stack([out[:, :2], nxt[:, 2:4], out[:, 2:]]), failed


def filter_samples(
    backend: Backend,
    drive: DriveLog,
    sim: Simulation,
    state: FilterSegment,
    k0: int,
    k1: int,
    sigma: tuple[float, float, float],
    weights_of: FreeWeights,
    *,
    should_stop: StopCheck = None,
) -> FilterSegment:
    """Predict and update over samples k0 < k ≤ k1 of ``drive``, where the drive lives.

    Run through :meth:`~.evaluate.Evaluator.run_on`: on a cluster, on the worker that
    holds the drive, so only the filter's state (x, P) goes back and forth, once per
    checkpoint, and every sample's sigma points go in one compiled step.
    """
    if backend.step is None:
        raise ValueError(f"the {backend.name} backend has no single-step function")
    from filterpy.kalman import MerweScaledSigmaPoints

    alpha, beta, kappa = sigma
    points = MerweScaledSigmaPoints(len(state.x), alpha=alpha, beta=beta, kappa=kappa)
    failures = state.sigma_failures
    nx = vehicle_states(sim)
    commands = None
    if not sim.plant.ideal:
        commands = np.full((drive.n_samples - 1, 3), np.nan)
        if state.commands is not None:
            commands[:k0] = state.commands[:k0]

    def fx(sigmas: np.ndarray, k: int) -> np.ndarray:
        nonlocal failures
        theta = weights_of(sigmas[:, nx:])
        if commands is None:
            nxt, failed = backend.step(drive, sim, k, sigmas[:, :4], theta)
        else:
            nxt, failed = _delayed_step(
                backend, drive, sim, k, sigmas[:, :nx], theta, commands, points.Wm
            )
        failures += int(failed.sum())
        return np.column_stack([nxt, sigmas[:, nx:]])

    ukf = _BatchedUKF(points, fx)
    ukf.x, ukf.P, ukf.Q, ukf.R = state.x.copy(), state.P.copy(), state.Q, state.R
    measured, seen = drive.measured_states(), _measured(sim)
    for k in range(k0, k1):
        try:
            ukf.predict(k=k)
            ukf.update(measured[k + 1], seen)
        except np.linalg.LinAlgError:
            return dataclasses.replace(state, sigma_failures=failures, failed_at=k + 1)
        if k % 16 == 0 and should_stop is not None and should_stop():
            raise Stopped
    return dataclasses.replace(state, x=ukf.x, P=ukf.P, sigma_failures=failures, commands=commands)


@register_tuner(
    "ukf", "unscented Kalman filter on [x, p̃] (paper), FilterPy", UnscentedKalmanOptions
)
def run(session: TuningSession, opts: UnscentedKalmanOptions) -> tuple[Status, str, dict[str, Any]]:
    problem = session.problem
    if problem.component != "paper_mpc":
        raise ConfigError(
            f"the ukf filters the paper planner's state [d, θ, κ, κ̇] sample by sample; "
            f"{problem.component} carries a delay buffer, previous inputs and a filter between "
            "samples, which it does not step: use gd, lm, ml, de or cmaes"
        )
    if problem.plant.tuned:
        raise ConfigError(
            "the ukf filters the weights behind a given plant: each sigma point's own dead"
            " time or lag would need its own plant maps at every sample; tune"
            f" {', '.join(problem.plant.tuned)} with gd, lm, ml, de or cmaes"
        )
    sim = problem.simulation
    nx = vehicle_states(sim)
    q_x = Q_J if nx == 4 else np.concatenate([Q_J, Q_J[2:]])
    nq = session.dim
    weights_of = problem.free_weights
    sigma = (opts.alpha, opts.beta, opts.kappa)
    q = session.q0.copy()
    total = problem.n_samples * opts.passes
    done = 0
    state = FilterSegment(
        x=np.zeros(nx + nq),
        P=np.eye(nx + nq) * opts.p0,
        Q=np.diag(np.concatenate([q_x, np.full(nq, opts.mu_e)])),
        R=np.diag(opts.r_e),
    )
    for _ in range(opts.passes):
        for index, drive in enumerate(problem.drives):
            P = state.P.copy()
            if done:  # the weights' covariance carries over; the vehicle's state starts again
                P[:nx, :nx] = np.eye(nx) * opts.p0
                P[:nx, nx:] = P[nx:, :nx] = 0.0
            x0 = initial_state(drive)
            if nx == 6:  # the plan and the vehicle start on the recorded curvature
                x0 = np.r_[x0, x0[2:]]
            state = dataclasses.replace(state, x=np.concatenate([x0, q]), P=P, commands=None)
            marks = np.linspace(0, drive.n_samples - 2, opts.checkpoints + 1)[1:].astype(int)
            k0 = 0
            for mark in sorted(set(marks.tolist())):
                state = session.run_on(
                    index, filter_samples, state, k0, mark + 1, sigma, weights_of
                )
                if state.failed_at is not None:
                    return (
                        Status.FAILED,
                        "the filter's covariance lost positive definiteness at sample "
                        f"{state.failed_at}",
                        {"sigma_failures": state.sigma_failures},
                    )
                done += mark + 1 - k0
                k0 = mark + 1
                q = state.x[nx:].copy()
                session.report(session.cost(q), q, progress=done / total)
            q = state.x[nx:].copy()
    return (
        Status.DONE,
        f"filtered {opts.passes} pass(es) over {problem.n_samples} samples",
        {
            "sigma_failures": state.sigma_failures,
            "final_covariance_p_tilde": state.P[nx:, nx:].tolist(),
        },
    )
