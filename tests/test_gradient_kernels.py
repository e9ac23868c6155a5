"""The compiled micro-force kernels of gradient plasticity against their numpy references
(gimpx.gradient.kernels.push_forward, micro_force) and against independent formulas."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from gimpx.errors import ConvergenceError  # noqa: E402
from gimpx.gradient.kernels import (  # noqa: E402
    micro_force,
    micro_force_numpy,
    push_forward,
    push_forward_numpy,
)


def _inputs(rng, n: int, d: int, nh: int):
    increment = 0.3 * rng.standard_normal((n, d, d))
    return increment, rng.standard_normal((n, d)), rng.standard_normal((n, nh, d))


@pytest.mark.parametrize("d", [1, 2, 3])
def test_push_forward_compiled_equals_numpy(d):
    rng = np.random.default_rng(11 + d)
    increment, grad, grad_h = _inputs(rng, 500, d, 4 ** d)
    fast = push_forward(increment, grad, grad_h, compiled=True)
    reference = push_forward_numpy(increment, grad, grad_h)
    for a, b in zip(fast, reference, strict=True):
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("compiled", [True, False])
def test_push_forward_is_the_gradient_in_the_current_configuration(compiled):
    """For a linear field phi(X) = g . X and the map x = dF X, grad_x phi = dF^-T g: the
    row vector g dF^-1, checked with a solve instead of an inverse."""
    rng = np.random.default_rng(5)
    increment, grad, grad_h = _inputs(rng, 50, 3, 64)
    current, current_h = push_forward(increment, grad, grad_h, compiled=compiled)
    dF = np.eye(3) + increment
    expected = np.linalg.solve(dF.transpose(0, 2, 1), grad[:, :, None])[:, :, 0]
    assert np.allclose(current, expected, rtol=0, atol=1e-12)
    expected_h = np.linalg.solve(dF.transpose(0, 2, 1)[:, None], grad_h[..., None])[..., 0]
    assert np.allclose(current_h, expected_h, rtol=0, atol=1e-11)


def test_push_forward_of_an_inverted_point_cuts_the_step():
    increment = np.zeros((3, 2, 2))
    increment[1] = [[-1.0, 0.0], [0.0, 0.0]]  # dF = diag(0, 1)
    with pytest.raises(ConvergenceError, match="material point 1 inverted"):
        push_forward(increment, np.ones((3, 2)), np.ones((3, 16, 2)), compiled=True)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_micro_force_compiled_equals_numpy(d):
    rng = np.random.default_rng(3 + d)
    n, nh = 400, 4 ** d
    h = rng.standard_normal((n, nh))
    _, grad, grad_h = _inputs(rng, n, d, nh)
    kbar, kappa = rng.standard_normal(n), rng.random(n)
    volume = rng.random(n)
    fast = micro_force(h, grad_h, grad, kbar, kappa, volume, 200.0, 0.7, compiled=True)
    reference = micro_force_numpy(h, grad_h, grad, kbar, kappa, volume, 200.0, 0.7)
    for a, b in zip(fast, reference, strict=True):
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))


def test_micro_force_by_hand():
    """One point in 2D with two Hermite functions, the residual and scale written out."""
    h = np.array([[0.5, -2.0]])
    grad_h = np.array([[[1.0, 2.0], [0.0, -1.0]]])
    grad = np.array([[3.0, 4.0]])
    kbar, kappa, volume = np.array([0.2]), np.array([0.5]), np.array([2.0])
    chi, c = 10.0, 0.1
    for compiled in (True, False):
        r, s = micro_force(h, grad_h, grad, kbar, kappa, volume, chi, c, compiled=compiled)
        # r_b = v (c grad h_b . g + h_b chi (kbar - kappa)), chi (kbar - kappa) = -3
        assert np.allclose(r, [[2.0 * (0.1 * 11.0 + 0.5 * -3.0),
                                2.0 * (0.1 * -4.0 - 2.0 * -3.0)]], rtol=0, atol=1e-14)
        # s_b = v (chi |h_b| (|kbar| + |kappa|) + c |grad h_b| |g|), |g| = 5
        assert np.allclose(s, [[2.0 * (10 * 0.5 * 0.7 + 0.1 * np.sqrt(5.0) * 5.0),
                                2.0 * (10 * 2.0 * 0.7 + 0.1 * 1.0 * 5.0)]], rtol=0, atol=1e-14)
