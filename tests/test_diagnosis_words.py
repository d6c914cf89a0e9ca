"""The diagnosis's words where its numbers used to mislead: a range that is the bounds, a
range too narrow for three digits, "on" a bound of 0, a start moved off a bound, and the
number of drives. The cost surfaces are handed to diagnose() as its ``costs``: each case
needs one shape of J around the tuned point, which no short real drive has on demand."""

from __future__ import annotations

import numpy as np
import pytest

from lattune_core import TuningProblem
from lattune_core.explain.diagnosis import diagnose

from conftest import fastest_backend

J = 10.0  # the tuned cost of the surfaces below


def report(problem: TuningProblem, curvature: float) -> dict:
    """An identifiability report saying every free weight is determined, with J's inverse
    Gauss–Newton curvature ``curvature`` on each (log p), the others not moving along."""
    k = int(problem.free_mask.sum())
    return {
        "available": True,
        "rank": k,
        "not_identifiable": [],
        "null_directions": [],
        "inverse_gram_log": (curvature * np.eye(k)).tolist(),
        "effective_rows": 100.0,
    }


@pytest.fixture(scope="module")
def paper(test_track) -> TuningProblem:
    return TuningProblem(test_track, backend=fastest_backend())


def test_a_range_that_reaches_both_bounds_is_said_to_be_undetermined(test_track, planted) -> None:
    """A report that calls a weight determined is overruled by checks that fit everywhere."""
    problem = TuningProblem((test_track, planted), backend=fastest_backend())
    p = problem.bounds.p0

    def flat(sets: np.ndarray) -> np.ndarray:
        return np.full(len(sets), J)

    diagnosis = diagnose(problem, p, 2 * J, J, report(problem, 1e6), flat)
    (w_d,) = [e for e in diagnosis.explanations if e.startswith("w_d is ")]
    assert w_d == (
        "w_d is not determined by these 2 drives: every value within its bounds "
        "(1e-06 to 1e+05) fits within 1 % of the cost."
    )
    assert diagnosis.details["weights"]["w_d"]["determined"] is False
    assert diagnosis.details["weights"]["w_d"]["fits_whole_range"] is True


def test_a_narrow_range_is_printed_with_the_digits_that_tell_its_ends_apart(paper) -> None:
    """J rises by 1 % within ±0.07 % of each weight: three digits would print "a to a"."""
    p = paper.bounds.p0.copy()
    free = paper.free_mask
    h = 1e-3  # log p at which J has risen by 2 %

    def narrow(sets: np.ndarray) -> np.ndarray:
        offsets = np.log(sets[:, free]) - np.log(p[free])
        return J * (1.0 + 0.02 * ((offsets / h) ** 2).sum(axis=1))

    diagnosis = diagnose(paper, p, 2 * J, J, report(paper, h * h / (0.01 * J)), narrow)
    (w_d,) = [e for e in diagnosis.explanations if e.startswith("w_d is ")]
    low, high = diagnosis.details["weights"]["w_d"]["fits_within_1pct"]
    assert low < p[0] < high and f"{low:.3g}" == f"{high:.3g}"  # the case three digits hide
    assert w_d == (
        f"w_d is determined by this drive: anything from {low:.4g} to {high:.4g} fits "
        "within 1 % of the cost."
    )
    assert f"{low:.4g}" != f"{high:.4g}"


def test_a_weight_no_checked_change_keeps_within_1_percent_is_pinned(paper) -> None:
    p = paper.bounds.p0.copy()

    def sharp(sets: np.ndarray) -> np.ndarray:
        return np.where((sets == p).all(axis=1), J, 2 * J)

    diagnosis = diagnose(paper, p, 2 * J, J, report(paper, 1e-6), sharp)
    (w_d,) = [e for e in diagnosis.explanations if e.startswith("w_d is ")]
    assert w_d.startswith("w_d is determined by this drive: pinned to 3.44: already the ")
    assert "smallest change checked (" in w_d and "raises the cost by more than 1 %" in w_d
    assert " to 3.44 " not in w_d


def test_an_undetermined_weight_the_runs_pin_is_determined_after_all(paper) -> None:
    """The identifiability report finds a flat direction (w_d with w_kappa), but every run
    along it raises J by more than 1 %: the runs overrule the linearisation, as they do
    for a "determined" weight whose range is the bounds (it said "not determined …:
    pinned to …", both at once)."""
    p = paper.bounds.p0.copy()
    k = int(paper.free_mask.sum())
    names = [n for n, f in zip(paper.names, paper.free_mask, strict=True) if f]
    null = {n: (1.0 if n in ("w_d", "w_kappa") else 0.0) for n in names}
    ident = {**report(paper, 1e-6), "rank": k - 1, "not_identifiable": ["w_d", "w_kappa"]}
    ident["null_directions"] = [null]

    def sharp(sets: np.ndarray) -> np.ndarray:
        return np.where((sets == p).all(axis=1), J, 2 * J)

    diagnosis = diagnose(paper, p, 2 * J, J, ident, sharp)
    (w_d,) = [e for e in diagnosis.explanations if e.startswith("w_d is ")]
    assert w_d.startswith("w_d is determined by this drive after all: pinned to 3.44: ")
    assert "(with w_kappa moving along) in which J does not change." in w_d
    assert "not determined" not in w_d
    assert diagnosis.details["weights"]["w_d"]["determined"] is True


@pytest.fixture(scope="module")
def autoware(test_track) -> TuningProblem:
    return TuningProblem(test_track, component="autoware_mpc")


def test_a_weight_that_left_its_bound_of_0_is_near_it_not_on_it(autoware) -> None:
    """heading_error's range is [0, 10]: it starts at 0.01 (the start moved inside) and
    0.00893 is 0.09 % of the range from 0, as far as the start itself."""
    p = autoware.bounds.p0.copy()
    g = autoware.names.index("heading_error")
    assert p[g] == pytest.approx(0.01)  # the default 0, moved inside
    p[g] = 0.00893
    diagnosis = diagnose(autoware, p, 2 * J, J, {"available": False, "reason": "none"}, None)
    (warning,) = [w for w in diagnosis.warnings if w.startswith("heading_error ")]
    assert warning.startswith("heading_error = 0.00893 is near its lower bound (0): ")
    assert "lower the lower bound" not in warning  # nothing below 0
    assert {"weight": "heading_error", "side": "lower", "on": False, "bound": 0.0} in (
        diagnosis.details["bounds"]
    )
    p[g] = 2.09e-9  # the README's example: where the tuner drove it, on 0
    diagnosis = diagnose(autoware, p, 2 * J, J, {"available": False, "reason": "none"}, None)
    assert any(
        w.startswith("heading_error = 2.09e-09 is on its lower bound") for w in diagnosis.warnings
    )


def test_a_start_moved_off_its_bound_is_said(autoware) -> None:
    """The set-up shows heading_error's start as 0 (the component's default), results as
    0.01 (where the tuning started): the diagnosis says why they differ."""
    diagnosis = diagnose(autoware, autoware.bounds.p0, 2 * J, J, {"available": False}, None)
    moved = [e for e in diagnosis.explanations if "started at" in e]
    assert moved == [
        "heading_error started at 0.01, not on its lower bound 0: a tuned entry cannot start "
        "on a bound, so it starts 0.1 % of its range inside."
    ]


def test_a_range_that_reaches_one_bound_names_it(paper) -> None:
    """J flat above each weight, rising below: the range ends at the upper bound, said so."""
    p = paper.bounds.p0.copy()
    free = paper.free_mask

    def one_sided(sets: np.ndarray) -> np.ndarray:
        below = np.maximum(np.log(p[free]) - np.log(sets[:, free]), 0.0)
        return J * (1.0 + 2.0 * (below**2).sum(axis=1))

    diagnosis = diagnose(paper, p, 2 * J, J, report(paper, 1e6), one_sided)
    (w_d,) = [e for e in diagnosis.explanations if e.startswith("w_d is ")]
    low, high = diagnosis.details["weights"]["w_d"]["fits_within_1pct"]
    assert high == pytest.approx(1e5) and low == pytest.approx(p[0])  # no checked step below
    assert w_d == (
        f"w_d is determined by this drive: anything from {low:.3g} to its upper bound 1e+05 "
        "fits within 1 % of the cost."
    )
