"""Simultaneous state and weight estimation with FilterPy's unscented Kalman filter.

The filter's state is [x, p̃]: x the component's vehicle state (the paper planner's
[d, θ, κ, κ̇]), the weights constant in the process model, the state moved by one
closed-loop step with them, measured by C y_d = [d, θ, κ, 0]. What x is, which of it is
measured and how it steps behind a plant is the component's step model (the contract's
``step_model``); a component without one is refused before the run, by the tuner's needs
(``Needs(one_step=True)``). Process noise Q_e = blkdiag(Q_J, μ_e I),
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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..backends import Backend
from ..drive import DriveLog
from ..errors import ConfigError
from ..evaluate.evaluator import StopCheck
from ..problem import FreeWeights
from ..sim import Simulation, Stopped
from ..tuning import Needs, Status, TunerSpec, TuningSession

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
    model = sim.spec.stepper()
    nx = model.size(sim)
    commands = model.commands(drive, sim, k0, state.commands)

    def fx(sigmas: np.ndarray, k: int) -> np.ndarray:
        nonlocal failures
        theta = weights_of(sigmas[:, nx:])
        nxt, failed = model.step(backend, drive, sim, k, sigmas[:, :nx], theta, commands, points.Wm)
        failures += int(failed.sum())
        return np.column_stack([nxt, sigmas[:, nx:]])

    ukf = _BatchedUKF(points, fx)
    ukf.x, ukf.P, ukf.Q, ukf.R = state.x.copy(), state.P.copy(), state.Q, state.R
    measured, seen = drive.measured_states(), model.measured(sim)
    for k in range(k0, k1):
        try:
            ukf.predict(k=k)
            ukf.update(measured[k + 1], seen)
        except np.linalg.LinAlgError:
            return dataclasses.replace(state, sigma_failures=failures, failed_at=k + 1)
        if k % 16 == 0 and should_stop is not None and should_stop():
            raise Stopped
    return dataclasses.replace(state, x=ukf.x, P=ukf.P, sigma_failures=failures, commands=commands)


def run(session: TuningSession, opts: UnscentedKalmanOptions) -> tuple[Status, str, dict[str, Any]]:
    problem = session.problem
    model = problem.simulation.spec.stepper()  # there: its needs are checked before the run
    if problem.plant.tuned:
        raise ConfigError(
            "the ukf filters the weights behind a given plant: each sigma point's own dead"
            " time or lag would need its own plant maps at every sample; tune"
            f" {', '.join(problem.plant.tuned)} with gd, lm, ml, de or cmaes"
        )
    sim = problem.simulation
    nx = model.size(sim)
    q_x = model.process_noise(sim)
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
            x0 = model.initial(drive, sim)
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


TUNER = TunerSpec(
    "ukf",
    "unscented Kalman filter on [x, p̃] (paper), FilterPy",
    UnscentedKalmanOptions,
    run,
    Needs(one_step=True),
)
