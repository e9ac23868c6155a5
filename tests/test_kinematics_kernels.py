"""The compiled small-strain kinematics (total strain, deformation update) equal their numpy
references and the closed forms."""

import numpy as np
import pytest

from gimpx.kinematics.small import (
    deformation_update,
    deformation_update_numpy,
    small_strain,
    small_strain_numpy,
)

pytest.importorskip("numba")


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compiled_small_strain_equals_the_reference(rng, dim):
    """eps_n + sym(grad) embedded in 3 x 3: the same numbers, and zero increment outside
    the d x d block."""
    n = 400
    grad = rng.standard_normal((n, dim, dim))
    strain_n = rng.standard_normal((n, 3, 3))
    fast = small_strain(strain_n, grad, compiled=True)
    np.testing.assert_array_equal(fast, small_strain_numpy(strain_n, grad))
    np.testing.assert_array_equal(fast[:, dim:, :], strain_n[:, dim:, :])
    np.testing.assert_allclose(fast[:, :dim, :dim] - strain_n[:, :dim, :dim],
                               0.5 * (grad + grad.transpose(0, 2, 1)), rtol=0, atol=1e-15)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compiled_deformation_update_equals_the_reference(rng, dim):
    """F = (I + grad) F_n: the compiled pass against the einsum reference and a matrix
    product per point."""
    n = 400
    grad = rng.standard_normal((n, dim, dim)) * 0.1
    F_n = np.eye(3) + rng.standard_normal((n, 3, 3)) * 0.1
    fast = deformation_update(grad, F_n, compiled=True)
    slow = deformation_update_numpy(grad, F_n)
    assert np.abs(fast - slow).max() <= 1e-15 * np.abs(slow).max()
    one = np.eye(3)
    one[:dim, :dim] += grad[3]
    np.testing.assert_allclose(fast[3], one @ F_n[3], rtol=0, atol=1e-15)
