"""A batch of weight sets on one drive runs in groups of bounded memory, with the same numbers."""

from __future__ import annotations

import tracemalloc

import numpy as np

from lattune_bench.suite import repeat_drive
from lattune_core.backends import get_backend
from lattune_core.components.paper_mpc.settings import P0
from lattune_core.evaluate.evaluator import (
    COST,
    GRADIENT,
    JACOBIAN,
    RUNS,
    evaluate_drive,
    run_bytes,
)
from lattune_core.sim import Simulation

SIM = Simulation()


def weight_sets(m: int) -> np.ndarray:
    return P0 * np.exp(np.random.default_rng(11).normal(0.0, 0.4, size=(m, 5)))


def test_groups_of_one_give_the_numbers_of_one_batch(planted) -> None:
    backend, weights = get_backend("fast", "paper_mpc"), weight_sets(5)
    for want in (COST, RUNS, JACOBIAN | GRADIENT):
        whole = evaluate_drive(backend, planted, SIM, weights, want=want)
        single = run_bytes(planted, weights.shape[1], want)
        alone = evaluate_drive(backend, planted, SIM, weights, want=want, batch_bytes=single)
        for a, b in zip(whole, alone, strict=True):
            assert a.cost == b.cost and a.failure == b.failure
            for name in ("residuals", "gradient", "jacobian"):
                if getattr(a, name) is not None:
                    np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            if a.run is not None:
                np.testing.assert_array_equal(a.run.states, b.run.states)


def test_a_batch_of_costs_holds_a_group_of_runs_not_the_whole_batch(planted) -> None:
    """16 costs on a drive of 8 laps: at most 2 runs at a time hold a fraction of the memory."""
    backend, weights = get_backend("fast", "paper_mpc"), weight_sets(16)
    drive = repeat_drive(planted, 8)
    evaluate_drive(backend, drive, SIM, weights[:1])  # the drive's data prepared, cached

    def peak(batch_bytes: int) -> tuple[int, list[float]]:
        tracemalloc.start()
        try:
            costs = [
                r.cost
                for r in evaluate_drive(backend, drive, SIM, weights, batch_bytes=batch_bytes)
            ]
            return tracemalloc.get_traced_memory()[1], costs
        finally:
            tracemalloc.stop()

    whole, costs = peak(16 * run_bytes(drive, 5))
    grouped, grouped_costs = peak(2 * run_bytes(drive, 5))
    assert grouped_costs == costs
    assert whole > 8 * run_bytes(drive, 5)  # the whole batch's runs are held at once
    assert grouped < whole / 3
