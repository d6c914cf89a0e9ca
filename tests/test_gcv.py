"""The compiled GCV choice of λ and the spline fitted with it are SciPy's own, bit for bit, on
the paths the import fits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from lattune_bench.samples import random_road
from lattune_core.io.gcv import NaturalBasis
from lattune_core.io.projection import thinned


def chord(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])


def road_points(spacing: float, noise: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Map points of a random road (arcs and clothoids) every ``spacing`` m, with white noise."""
    rng = np.random.default_rng(seed)
    road = random_road(rng, 300.0)
    s = np.arange(0.0, road.length, spacing)
    theta = np.interp(s, road.s, road.theta)
    x, y = np.cumsum(spacing * np.cos(theta)), np.cumsum(spacing * np.sin(theta))
    return x + rng.normal(0.0, noise, len(s)), y + rng.normal(0.0, noise, len(s))


def grid_staircase(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A grid planner's path on a 5 cm costmap, averaged as the import does."""
    x, y = road_points(0.05, 0.0, seed)
    return thinned(np.round(x / 0.05) * 0.05, np.round(y / 0.05) * 0.05)


CASES = {
    "clean, 2 m apart": road_points(2.0, 0.0, 1),
    "2 mm noise, 1 m apart": road_points(1.0, 0.002, 2),
    "5 cm noise, 2 m apart": road_points(2.0, 0.05, 3),
    "grid staircase, averaged": grid_staircase(4),
    "uneven spacing": tuple(
        v[np.sort(np.random.default_rng(5).choice(300, 120, replace=False))]
        for v in road_points(1.0, 0.01, 5)
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_the_spline_is_scipys_cross_validated_one(case: str) -> None:
    x, y = CASES[case]
    u = chord(x, y)
    basis = NaturalBasis(u)  # one basis for both coordinates, as the import fits them
    for values in (x, y):
        theirs = make_smoothing_spline(u, values)
        ours = basis.spline(values, basis.gcv_lambda(values))
        assert ours.k == theirs.k == 3
        assert np.array_equal(ours.t, theirs.t)
        assert np.array_equal(ours.c, theirs.c), case


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("lam", [0.0, 1e-3, 2.5, 4e4])
def test_the_spline_of_a_given_lambda_is_scipys(case: str, lam: float) -> None:
    """λ given (an ``[import] smoothing`` wavelength): the fit alone, SciPy's bit for bit."""
    x, y = CASES[case]
    u = chord(x, y)
    basis = NaturalBasis(u)
    for values in (x, y):
        theirs = make_smoothing_spline(u, values, lam=lam)
        ours = basis.spline(values, lam)
        assert np.array_equal(ours.t, theirs.t)
        assert np.array_equal(ours.c, theirs.c), case


@pytest.mark.parametrize("n", [5, 6, 7, 8, 9])
def test_the_fewest_points_a_smoothing_spline_takes(n: int) -> None:
    rng = np.random.default_rng(n)
    u = np.cumsum(rng.uniform(0.3, 1.2, n))
    values = np.sin(u / 3.0) + rng.normal(0.0, 0.05, n)
    theirs = make_smoothing_spline(u, values)
    basis = NaturalBasis(u)
    assert np.array_equal(basis.spline(values, basis.gcv_lambda(values)).c, theirs.c)


def test_what_scipy_refuses_the_basis_refuses_in_its_words() -> None:
    u = np.arange(8.0)
    refusals = [
        (u[:4], "at least 5"),
        (u[::-1], "ascending"),
        (np.r_[u[:3], u[2:]], "ascending"),  # a repeated abscissa
    ]
    for x, words in refusals:
        with pytest.raises(ValueError, match=words) as theirs:
            make_smoothing_spline(x, np.sin(x), lam=1.0)
        with pytest.raises(ValueError, match=words) as ours:
            NaturalBasis(x)
        assert str(ours.value) == str(theirs.value)
    with pytest.raises(ValueError, match="non-negative"):
        NaturalBasis(u).spline(np.sin(u), -1.0)
