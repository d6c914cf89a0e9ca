"""The discretisation is exact: it equals the matrix exponential of the continuous model."""

import numpy as np
import pytest
from scipy.linalg import expm

from lattune_core.components.paper_mpc.model import continuous, discretize


@pytest.mark.parametrize("v", [0.0, 3.0, 16.7, 25.0, 40.0])
@pytest.mark.parametrize("T", [0.08, 0.1, 0.3])
def test_discretisation_is_the_matrix_exponential(v: float, T: float) -> None:
    a_c, b_c, e_c = continuous(v)
    # Augment [x; u; z] with u and z held over the step: exp(M T) = [[A, B, E], [0, I]].
    m = np.zeros((6, 6))
    m[:4, :4] = a_c
    m[:4, 4] = b_c
    m[:4, 5] = e_c
    phi = expm(m * T)
    a, b, e = discretize(v, T)
    np.testing.assert_allclose(a, phi[:4, :4], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b, phi[:4, 4], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(e, phi[:4, 5], rtol=1e-12, atol=1e-14)


def test_straight_driving_keeps_a_parallel_offset() -> None:
    # Heading equal to the reference heading and no curvature: d stays where it is.
    a, _, e = discretize(20.0, 0.3)
    x = np.array([0.5, 0.1, 0.0, 0.0])
    np.testing.assert_allclose(a @ x + e * 0.1, x)
