"""CMA-ES with IPOP restarts (the ``cma`` package), polished by ``lm``.

A global search: each generation samples weight sets from a Gaussian whose
covariance adapts to the cost's landscape; when a run converges or stalls it
restarts from a random point with the population doubled (IPOP, Auger & Hansen
2005), which trades speed for a wider view. It searches u ∈ [0, 1]ᵏ, each free
weight log-uniform inside its bounds (:meth:`TuningProblem.free_from_unit`), and
hands each generation to the evaluator as one batch. One iteration is one
generation, its best member the current weights. It ends when the budget of
closed-loop runs would be exceeded by one more generation or after ``restarts``
restarts; then ``lm`` polishes the best point (exact gradients where the backend has
them, else finite differences). No evaluation may pass ``max_evaluations``, the
polish's finite differences included.

A run ends by a convergence rule once its population has collapsed: ``tolx`` when
every weight's search spread (σ·√Cᵢᵢ in the unit cube) is below it, ``tolfunrel``
when a generation's costs lie within that fraction of the run's improvement so far
(``cma``'s rules, with tolerances for closed-loop costs: its defaults, 1e−11, are
never met by a cost that is piecewise smooth in the weights, so every run used to
spend the whole budget). The message and ``extra["ended_by"]`` name the rule that
ended each run (or ``budget``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..tuning import Needs, Status, TunerSpec, TuningSession
from .de import _FAILED_COST, polish, search_budget


@dataclass(frozen=True)
class CmaesOptions:
    max_evaluations: int = field(
        default=3000,
        metadata={
            "help": "budget of closed-loop runs for the whole tuning: over all drives (one "
            "weight set on 6 drives is 6 runs), the lm polish included"
        },
    )
    sigma0: float = field(
        default=0.25, metadata={"help": "initial step, as a fraction of each log-weight range"}
    )
    popsize: int = field(
        default=0, metadata={"help": "first population (0: CMA-ES's default 4 + 3 ln k)"}
    )
    restarts: int = field(
        default=4, metadata={"help": "IPOP restarts, each with the population doubled"}
    )
    tolx: float = field(
        default=1e-3,
        metadata={
            "help": "a run has converged when every weight's search spread is below this "
            "fraction of its log-range (the population has collapsed)"
        },
    )
    tolfunrel: float = field(
        default=1e-3,
        metadata={
            "help": "a run has converged when a generation's costs lie within this fraction of "
            "the run's improvement so far"
        },
    )
    seed: int = field(default=0, metadata={"help": "random seed: the same seed, the same search"})
    polish: bool = field(
        default=True, metadata={"help": "polish the best point with lm (exact or numerical)"}
    )
    polish_max_nfev: int = field(
        default=50, metadata={"help": "the polish's budget of residual evaluations"}
    )

    def __post_init__(self) -> None:
        if self.max_evaluations < 1 or self.polish_max_nfev < 1:
            raise ValueError("max_evaluations and polish_max_nfev must be at least 1")
        if not 0 < self.sigma0 <= 1:
            raise ValueError("sigma0 must be in (0, 1]")
        if self.popsize < 0 or self.restarts < 0:
            raise ValueError("popsize and restarts must not be negative")
        if not (self.tolx >= 0 and self.tolfunrel >= 0):
            raise ValueError("tolx and tolfunrel must not be negative")


def run(session: TuningSession, opts: CmaesOptions) -> tuple[Status, str, dict[str, Any]]:
    session.budget = opts.max_evaluations  # the progress of every report, the polish's too
    with session.capped(opts.max_evaluations):
        return _search(session, opts)


def _search(session: TuningSession, opts: CmaesOptions) -> tuple[Status, str, dict[str, Any]]:
    import cma  # on first use: the registry lists every tuner without loading its library

    problem = session.problem
    k = session.dim
    per_set = len(problem.drives)
    rng = np.random.default_rng(opts.seed)
    start = problem.unit_from_free(session.q0)
    popsize = opts.popsize or 4 + int(3 * np.log(k))
    ends: list[str] = []
    budget_hit = False
    budget = search_budget(opts.max_evaluations, opts.polish, opts.polish_max_nfev, per_set)
    for restart in range(opts.restarts + 1):
        es = cma.CMAEvolutionStrategy(
            start,
            opts.sigma0,
            {
                "bounds": [0.0, 1.0],
                "popsize": popsize,
                "seed": int(rng.integers(1, 2**31 - 1)),
                "verbose": -9,
                "tolx": opts.tolx,
                "tolfunrel": opts.tolfunrel,
            },
        )
        while not es.stop():
            if session.nfev + popsize * per_set > budget:
                budget_hit = True
                break
            units = es.ask()
            j = session.costs([problem.free_from_unit(u) for u in units])
            es.tell(units, np.where(np.isfinite(j), j, _FAILED_COST).tolist())
            q = problem.free_from_unit(units[int(np.argmin(j))])
            session.report(session.cost(q), q)
        if budget_hit:
            ends.append("budget")
            break
        ends.append(", ".join(f"{key}" for key in es.stop()))
        if restart < opts.restarts:
            start, popsize = rng.uniform(0.0, 1.0, k), 2 * popsize
    status = Status.BUDGET if budget_hit else Status.DONE
    converged = len(ends) - budget_hit
    ended = f"{converged} of {opts.restarts + 1} runs ended by their own rule"
    search = f"CMA-ES: {ended}" + (f" ({'; '.join(ends[:converged])})" if converged else "")
    if budget_hit:
        search += ", then the budget of closed-loop runs was spent"
    tail, extra = polish(session, opts.polish, opts.polish_max_nfev, opts.max_evaluations)
    return status, search + tail, {"restarts_done": converged, "ended_by": ends, **extra}


# gradients: the polish's
TUNER = TunerSpec(
    "cmaes",
    "CMA-ES with IPOP restarts (cma), global, lm polish",
    CmaesOptions,
    run,
    Needs(gradients=True),
)
