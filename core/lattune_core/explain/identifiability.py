"""Which weight directions a drive determines, from the Gauss–Newton Hessian in log-weights.

The MPC's solution does not change when all five weights are multiplied by one
factor, so J is flat along log p + c·1 and a drive fixes the weights only up to
scale. More generally, the Gauss–Newton Hessian H = 2 JᵣᵀJᵣ of J with respect
to log p (Jᵣ = ∂r/∂log p, r the residuals) has one eigenvalue near zero per
direction the drive does not determine; its eigenvectors say which.

Standard errors come from one function, :func:`gauss_newton_covariance`: an SVD
of Jᵣ over the free weights with an explicit rank tolerance. A weight with a
component in the null space is not identifiable (standard error ∞): the drive
lets it move without changing J, so no finite error is true of it.

Residuals of a closed loop are not independent: the d residual at lm's optimum
on the test track has a lag-1 autocorrelation of 0.98. Each channel of each
drive (d, θ, κ over the samples) gets its integrated autocorrelation time τ
(:func:`autocorrelation_time`); the covariance is the sandwich
σ² (JᵣᵀJᵣ)⁺ (Σ_c τ_c J_cᵀJ_c) (JᵣᵀJᵣ)⁺, which is the independent one where every
τ is 1 and τ times it where all are τ; the effective number of rows
M_eff = M / τ_J (τ_J: the τ_c weighted by each series' share of J) is what the
diagnosis's noise rule counts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cost import Channels, recorded
from ..drive import DriveLog
from ..evaluate.evaluator import JACOBIAN, Evaluator
from ..evaluate.finite_differences import Steps

# A direction whose singular value is below RANK_RTOL × the largest is a null direction:
# its standard error would be over 10⁶ times the best determined one's, and the exact
# sensitivities (refined QPs) are accurate far below that, so the cut is not noise-driven.
RANK_RTOL = 1e-6
# A weight is not identifiable once a null direction moves it by more than this share of
# the direction's length (below: moving it by a factor e needs a 10³-fold move of others).
NULL_SHARE = 1e-3


# Sokal's automatic window: the sum of autocorrelations stops at the first lag m ≥ C τ(m).
TAU_WINDOW = 5.0
# τ̂ of white noise scatters about 1 by √(2(2m + 1)/n) (Sokal); below this many of those
# above 1 a channel counts as white (τ = 1), so white residuals give the independent numbers.
TAU_WHITE_SIGMAS = 2.0


def autocorrelation_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time τ = 1 + 2 Σ ρ(t) of the series ``x``, at least 1.

    Summed up to Sokal's automatic window (the first lag m ≥ 5 τ(m)); a τ̂ within
    ``TAU_WHITE_SIGMAS`` of its white-noise scatter above 1 is taken as 1.
    """
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = len(x)
    if n < 4 or not np.any(x):
        return 1.0
    spectrum = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    acf /= acf[0]
    taus = 2.0 * np.cumsum(acf) - 1.0
    lags = np.arange(n)
    inside = np.flatnonzero(lags >= TAU_WINDOW * taus)
    m = int(inside[0]) if inside.size else n - 1
    tau = float(taus[m])
    white = 1.0 + TAU_WHITE_SIGMAS * np.sqrt(2.0 * (2 * m + 1) / n)
    return tau if tau > white else 1.0


@dataclass(frozen=True, eq=False)
class Covariance:
    """Cov(θ) = σ² V_r diag(1/s²) V_rᵀ over the determined directions (SVD Jᵣ = U S Vᵀ).

    ``std_error`` is ∞ and ``determined`` False for a parameter with a component in
    the null space (``null_space``: columns spanning it); ``matrix`` has ∞ in such a
    parameter's row and column. ``rows`` counts the informative residual rows and
    σ² = ‖r‖²/(rows − rank). ``tau`` is each residual series' autocorrelation time,
    ``effective_rows`` = rows / τ_J (τ weighted by the series' shares of ‖r‖²), and
    ``inverse_gram`` (JᵣᵀJᵣ)⁺ over the determined directions: J's own curvature,
    whatever the noise.
    """

    matrix: np.ndarray
    std_error: np.ndarray
    determined: np.ndarray
    singular_values: np.ndarray
    rank: int
    null_space: np.ndarray
    sigma2: float
    rows: int
    tau: tuple[float, ...] = ()
    effective_rows: float = 0.0
    inverse_gram: np.ndarray | None = None


def gauss_newton_covariance(
    r: np.ndarray,
    jac: np.ndarray,
    informative: np.ndarray | None = None,
    series: Sequence[np.ndarray] | None = None,
) -> Covariance:
    """Covariance of the parameters θ of residuals r(θ) with Jacobian ``jac`` (M×k).

    ``informative`` marks the residual rows that measure something: in lattune the
    d, θ, κ rows of every sample after the first. The first sample is the closed
    loop's start, copied from the recording (r = 0 whatever the weights), and κ̇ is
    not measured (its tiny Q_J weight only keeps it from drifting). Counting such
    rows would inflate M and shrink σ² = ‖r‖²/(M − rank), making every weight look
    better determined than the drive allows.

    ``series`` are the row indices of each residual time series (one channel of
    one drive, in time order: :func:`residual_series`), whose autocorrelation
    times widen the covariance; None treats every row as independent.
    """
    rows = np.ones(r.size, dtype=bool) if informative is None else np.asarray(informative)
    r_i, j_i = r[rows], jac[rows]
    k = jac.shape[1]
    # Vᵀ whole (k×k) but U only as wide as the rows' rank can be: a full U is M×M, 137 GiB
    # for the 135 357 rows of a one-hour drive, so the report failed on every long drive.
    _, s, vt = np.linalg.svd(j_i, full_matrices=len(j_i) < k)
    s = np.concatenate([s, np.zeros(k - s.size)])
    rank = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    v_r, null = vt[:rank].T, vt[rank:].T
    dof = max(int(rows.sum()) - rank, 1)
    sigma2 = float(r_i @ r_i) / dof
    inverse_gram = (v_r / s[:rank] ** 2) @ v_r.T
    taus = tuple(autocorrelation_time(r[index]) for index in series or ())
    if any(tau > 1.0 for tau in taus):
        meat = np.zeros((k, k))
        for index, tau in zip(series or (), taus, strict=True):
            meat += tau * jac[index].T @ jac[index]
        matrix = sigma2 * inverse_gram @ meat @ inverse_gram
    else:
        matrix = sigma2 * inverse_gram
    # The rows' effective number for J: M / τ_J, τ_J the τ of the series weighted by their
    # share of J (a channel that carries no cost adds no correlation to it).
    shares = np.array([float(r[index] @ r[index]) for index in series or ()])
    tau_j = float(np.dot(shares, taus) / shares.sum()) if shares.size and shares.sum() > 0 else 1.0
    effective = float(rows.sum()) / tau_j
    determined = np.linalg.norm(null, axis=1) <= NULL_SHARE if null.size else np.ones(k, bool)
    matrix[~determined, :] = np.inf
    matrix[:, ~determined] = np.inf
    std_error = np.where(determined, np.sqrt(np.maximum(np.diag(matrix), 0.0)), np.inf)
    return Covariance(
        matrix,
        std_error,
        determined,
        s,
        rank,
        null,
        sigma2,
        int(rows.sum()),
        taus,
        float(effective),
        inverse_gram,
    )


def _measured(drive: DriveLog, channels: Channels) -> list[int]:
    """The channels the drive has a recording of (κ̇ and a missing steering report not)."""
    return [i for i, c in enumerate(channels) if c.recorded and recorded(drive, c) is not None]


def informative_rows(
    drives: Sequence[DriveLog], channels: Channels, appended: Sequence[int] | None = None
) -> np.ndarray:
    """The rows of the stacked residuals that measure something (see gauss_newton_covariance).

    ``appended``: the rows each drive's residuals carry after its samples' (a tuning within
    KPI limits adds its penalty's, :meth:`.limits.Penalty.rows`), which measure nothing."""
    masks = []
    for i, drive in enumerate(drives):
        mask = np.zeros((drive.n_samples, len(channels)), dtype=bool)
        mask[1:, _measured(drive, channels)] = True
        masks += [mask.ravel(), np.zeros(0 if appended is None else appended[i], dtype=bool)]
    return np.concatenate(masks)


def residual_series(
    drives: Sequence[DriveLog], channels: Channels, appended: Sequence[int] | None = None
) -> list[np.ndarray]:
    """Row indices of the stacked residuals per drive and measured channel (d, θ, κ), in time
    order, the start sample left out: the series whose autocorrelation the covariance counts
    (``appended`` as for :func:`informative_rows`)."""
    series, offset, width = [], 0, len(channels)
    for i, drive in enumerate(drives):
        samples = np.arange(1, drive.n_samples)
        series += [offset + width * samples + c for c in _measured(drive, channels)]
        offset += width * drive.n_samples + (0 if appended is None else appended[i])
    return series


def series_channels(drives: Sequence[DriveLog], channels: Channels) -> list[str]:
    """The channel of each of :func:`residual_series`'s series."""
    return [channels[c].name for drive in drives for c in _measured(drive, channels)]


def residual_jacobian_log(
    evaluator: Evaluator,
    weights: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
    steps: Steps | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals r and ∂r/∂log p (M×P) over the evaluator's drives: exact, or by finite
    differences within ``steps`` where the backend has no sensitivities."""
    weights = np.asarray(weights, dtype=float)
    differenced = {"steps": steps} if not evaluator.has_sensitivities else {}
    (evaluation,) = evaluator.evaluate(
        weights, want=JACOBIAN, should_stop=should_stop, **differenced
    )
    return evaluation.residuals, evaluation.jacobian * weights[None, :]


def identifiability(
    evaluator: Evaluator,
    weights: np.ndarray,
    free: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
    steps: Steps | None = None,
) -> dict[str, Any]:
    """Eigen-directions of the Gauss–Newton Hessian in log p and standard errors at ``weights``
    on the evaluator's drives.

    ``std_error`` / ``std_error_log`` are ∞ for the weights listed in
    ``not_identifiable``; ``null_directions`` span the free weights' null space in log p.
    A backend without sensitivities gives ∂r/∂θ by finite differences within ``steps``
    (None: the component's bounds), and the report says ``numerical``.
    """
    r, jac = residual_jacobian_log(evaluator, weights, should_stop, steps)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
        return {"available": False, "reason": "a closed-loop run failed at these weights"}
    drives, channels = evaluator.drives, evaluator.sim.channels
    return {"numerical": not evaluator.has_sensitivities} | identifiability_report(
        r,
        jac,
        weights,
        free,
        informative_rows(drives, channels),
        residual_series(drives, channels),
        evaluator.sim.parameter_names,
        series_channels(drives, channels),
    )


def identifiability_report(
    r: np.ndarray,
    jac: np.ndarray,
    weights: np.ndarray,
    free: np.ndarray,
    informative: np.ndarray,
    series: Sequence[np.ndarray] | None,
    all_names: tuple[str, ...],
    series_names: Sequence[str],
) -> dict[str, Any]:
    """The report of :func:`identifiability` from residuals and ∂r/∂log p (M×P)."""
    rows = jac[informative]
    values, vectors = np.linalg.eigh(2.0 * rows.T @ rows)
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    scale = np.ones(len(all_names)) / np.sqrt(len(all_names))
    cov = gauss_newton_covariance(r, jac[:, free], informative, series)
    names = [n for n, f in zip(all_names, free, strict=True) if f]
    p_free = weights[free]
    return {
        "available": True,
        "eigenvalues": values.tolist(),
        "eigenvectors_log_weights": vectors.T.tolist(),
        "scale_direction_alignment": float(abs(vectors[:, -1] @ scale)),
        "relative_eigenvalues": (values / values[0]).tolist() if values[0] > 0 else [],
        "rank": cov.rank,
        "rank_rtol": RANK_RTOL,
        "singular_values_log": cov.singular_values.tolist(),
        "sigma2": cov.sigma2,
        "rows": cov.rows,
        "effective_rows": cov.effective_rows,
        "autocorrelation_time": _channel_taus(cov.tau, series_names),
        "not_identifiable": [n for n, d in zip(names, cov.determined, strict=True) if not d],
        "null_directions": [dict(zip(names, v.tolist(), strict=True)) for v in cov.null_space.T],
        "std_error": dict(zip(names, _product(p_free, cov.std_error).tolist(), strict=True)),
        "std_error_log": dict(zip(names, cov.std_error.tolist(), strict=True)),
        "covariance_log": cov.matrix.tolist(),
        "inverse_gram_log": cov.inverse_gram.tolist() if cov.inverse_gram is not None else [],
    }


def _product(p: np.ndarray, std_log: np.ndarray) -> np.ndarray:
    """p · σ(log p): 0 for a weight on a bound of 0 (a weight whose default is 0), ∞ where σ is."""
    with np.errstate(invalid="ignore"):
        out = p * std_log
    return np.where(np.isnan(out), np.inf, out)


def _channel_taus(taus: Sequence[float], names: Sequence[str]) -> dict[str, list[float]]:
    """The series' τ by channel, one per drive: {"d": [...], "theta": [...], "kappa": [...]}."""
    out: dict[str, list[float]] = {}
    for tau, name in zip(taus, names, strict=True):
        out.setdefault(name, []).append(tau)
    return out
