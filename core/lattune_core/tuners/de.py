"""Differential evolution (SciPy's ``differential_evolution``), polished by ``lm``.

A global search: a population of weight sets spread over the bounds evolves by
mutation and crossover, so it is not trapped where a local tuner's gradient
vanishes. It searches u ∈ (0, 1)ᵏ, each free weight log-uniform inside its
bounds (:meth:`TuningProblem.free_from_unit`), and hands each generation to the
evaluator as one batch (``vectorized=True``), so the closed-loop runs of a
generation go on in parallel. One iteration is one generation, its best member
the current weights. The search ends when the population has converged (SciPy's
``tol``) or the budget of closed-loop runs would be exceeded by one more
generation; then ``lm`` polishes the best point (exact gradients where the backend
has them, else finite differences). No evaluation may pass ``max_evaluations``, the
polish's finite differences included: the session refuses it and the search ends.

On the sample test track from p₀ (w_u held) it reaches J = 30.06 in about
1500 runs (seeds 0 and 1; 23 generations of 60, then the polish), the basin
that every local tuner misses (they stop at 34.63 or above); CMA-ES reaches
31.5 with the same budget. With Sobol initialisation and a population of 40
(rounded to 64) it converged to the 34.63 basin instead: the Latin hypercube
start and the larger population are what find the better basin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..tuning import Needs, Status, TunerSpec, TuningSession
from .lm import LevenbergMarquardtOptions, least_squares_from

# a failed closed-loop run is the worst of costs, but finite so that the population statistics stay
_FAILED_COST = 1e12


@dataclass(frozen=True)
class DifferentialEvolutionOptions:
    max_evaluations: int = field(
        default=2000,
        metadata={
            "help": "budget of closed-loop runs for the whole tuning: over all drives (one "
            "weight set on 6 drives is 6 runs), the lm polish included"
        },
    )
    popsize: int = field(
        default=15, metadata={"help": "population size per free weight (SciPy's popsize)"}
    )
    strategy: Literal["best1bin", "rand1bin", "currenttobest1bin", "best2bin", "rand2bin"] = field(
        default="best1bin", metadata={"help": "SciPy's mutation strategy"}
    )
    mutation: tuple[float, float] = field(
        default=(0.5, 1.0), metadata={"help": "differential weight, dithered in this range"}
    )
    recombination: float = field(default=0.7, metadata={"help": "crossover probability"})
    tol: float = field(
        default=0.01, metadata={"help": "stop when the population's cost spread is this small"}
    )
    init: Literal["latinhypercube", "sobol", "halton", "random"] = field(
        default="latinhypercube", metadata={"help": "how the first population covers the bounds"}
    )
    seed: int = field(default=0, metadata={"help": "random seed: the same seed, the same search"})
    polish: bool = field(
        default=True, metadata={"help": "polish the best point with lm (exact or numerical)"}
    )
    polish_max_nfev: int = field(
        default=50, metadata={"help": "the polish's budget of residual evaluations"}
    )

    def __post_init__(self) -> None:
        if self.max_evaluations < 1 or self.popsize < 1 or self.polish_max_nfev < 1:
            raise ValueError("max_evaluations, popsize and polish_max_nfev must be at least 1")
        if not (0 <= self.mutation[0] <= self.mutation[1] < 2):
            raise ValueError("mutation must be (low, high) with 0 ≤ low ≤ high < 2")
        if not 0 <= self.recombination <= 1 or not self.tol >= 0:
            raise ValueError("recombination must be in [0, 1] and tol non-negative")


def search_budget(budget: int, polish: bool, polish_max_nfev: int, drives: int) -> int:
    """The runs the search may spend: the budget less what the polish may need.

    Each of the polish's residual evaluations and Jacobians runs every drive once;
    at most a quarter of the budget is kept for it.
    """
    reserve = min(2 * polish_max_nfev * drives, budget // 4) if polish else 0
    return budget - reserve


def polish(
    session: TuningSession, enabled: bool, max_nfev: int, budget: int
) -> tuple[str, dict[str, Any]]:
    """``lm`` from the best point so far, exact gradients where the backend has them (else
    finite differences, whose runs count too), within what is left of the ``budget`` of
    runs; its message for the result."""
    if not enabled:
        return "", {}
    # exact: a residual evaluation and a Jacobian run every drive once each; numerical: lm's
    # max_nfev counts every run of its differences too
    per = 2 if session.exact_gradients("exact") else 1
    left = (budget - session.nfev) // (per * len(session.problem.drives))
    if left < 1:
        return "; no budget left for the lm polish", {}
    before = session.best_cost
    with session.capped(budget):
        _, message, extra = least_squares_from(
            session, session.best_q, LevenbergMarquardtOptions(max_nfev=min(max_nfev, left))
        )
    return (
        f"; lm polish {before:.6g} → {session.best_cost:.6g} ({message})",
        {"polish": {"cost_before": before, "cost_after": session.best_cost, **extra}},
    )


def run(
    session: TuningSession, opts: DifferentialEvolutionOptions
) -> tuple[Status, str, dict[str, Any]]:
    session.budget = opts.max_evaluations  # the progress of every report, the polish's too
    search = search_budget(
        opts.max_evaluations, opts.polish, opts.polish_max_nfev, len(session.problem.drives)
    )
    with session.capped(opts.max_evaluations):
        return _evolve(session, opts, search)


def _evolve(
    session: TuningSession, opts: DifferentialEvolutionOptions, search: int
) -> tuple[Status, str, dict[str, Any]]:
    from scipy.optimize import differential_evolution  # on first use, as every tuner's library

    problem = session.problem
    k = session.dim
    per_set = len(problem.drives)
    population = opts.popsize * k  # SciPy rounds it up to a power of 2 for Sobol init
    budget_hit = False

    def costs(units: np.ndarray) -> np.ndarray:
        nonlocal population
        population = units.shape[1]
        qs = [problem.free_from_unit(u) for u in units.T]
        j = session.costs(qs)
        return np.where(np.isfinite(j), j, _FAILED_COST)

    def generation(intermediate_result: Any) -> bool:
        nonlocal budget_hit
        q = problem.free_from_unit(intermediate_result.x)
        session.report(session.cost(q), q)
        budget_hit = session.nfev + population * per_set > search
        return budget_hit

    res = differential_evolution(
        costs,
        [(0.0, 1.0)] * k,
        strategy=opts.strategy,
        maxiter=max(1, search // (population * per_set)),
        popsize=opts.popsize,
        tol=opts.tol,
        mutation=opts.mutation,
        recombination=opts.recombination,
        rng=np.random.default_rng(opts.seed),
        callback=generation,
        polish=False,
        init=opts.init,
        x0=problem.unit_from_free(session.q0),
        updating="deferred",
        vectorized=True,
    )
    status = Status.BUDGET if budget_hit else Status.DONE if res.success else Status.ITERATION_LIMIT
    found = f"differential evolution: {res.message} after {res.nit} generations"
    tail, extra = polish(session, opts.polish, opts.polish_max_nfev, opts.max_evaluations)
    return status, found + tail, {"generations": int(res.nit), **extra}


# gradients: the polish's
TUNER = TunerSpec(
    "de",
    "differential evolution (SciPy), global, lm polish",
    DifferentialEvolutionOptions,
    run,
    Needs(gradients=True),
)
