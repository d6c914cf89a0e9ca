"""The covariance of a long drive's residuals: no M×M matrix, the numbers of a short one."""

from __future__ import annotations

import numpy as np

from lattune_core.explain.identifiability import gauss_newton_covariance


def test_the_covariance_of_an_hours_rows_needs_no_square_matrix() -> None:
    """135 000 rows (a one-hour drive at 12.5 Hz): a full SVD's U alone would be 136 GiB."""
    rng = np.random.default_rng(5)
    jac = rng.normal(size=(135_000, 5)) * np.array([1.0, 2.0, 0.5, 3.0, 1.0])
    jac[:, 4] = jac[:, 0] + jac[:, 1]  # one direction the rows do not determine
    r = rng.normal(scale=0.1, size=len(jac))
    cov = gauss_newton_covariance(r, jac)
    assert cov.rank == 4
    assert cov.null_space.shape == (5, 1)
    assert np.abs(jac @ cov.null_space).max() < 1e-9 * np.abs(jac).max()
    assert not cov.determined[[0, 1, 4]].any() and cov.determined[[2, 3]].all()


def test_fewer_rows_than_parameters_keep_the_whole_null_space() -> None:
    jac = np.random.default_rng(6).normal(size=(3, 5))
    cov = gauss_newton_covariance(np.ones(3), jac)
    assert cov.rank == 3 and cov.null_space.shape == (5, 2)
    np.testing.assert_allclose(jac @ cov.null_space, 0.0, atol=1e-12)


def test_the_inverse_gram_is_the_pseudo_inverse_of_jtj() -> None:
    jac = np.random.default_rng(7).normal(size=(400, 5))
    cov = gauss_newton_covariance(np.zeros(400), jac)
    np.testing.assert_allclose(cov.inverse_gram, np.linalg.inv(jac.T @ jac), rtol=1e-9)
