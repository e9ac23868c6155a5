"""The compiled locate-and-weigh pass (gimpx.stencil._weigh) equals its numpy reference."""

import numpy as np
import pytest

import gimpx
from gimpx.stencil import _local_stencil

pytest.importorskip("numba")


@pytest.mark.parametrize("cells, scheme, max_half_width", [
    ([9], "mpm", 0.3), ([9], "ugimp", 0.4), ([7, 6], "mpm", 0.3), ([7, 6], "ugimp", 0.24),
    ([7, 6], "cpgimp", 0.9), ([3, 9], "ugimp", 1.3), ([4, 3, 4], "mpm", 0.3),
    ([4, 3, 4], "ugimp", 0.3), ([1, 5], "ugimp", 0.5)])
def test_compiled_stencil_equals_the_numpy_reference(rng, cells, scheme, max_half_width):
    """Random points, some on nodes, faces and the grid's boundary (cut domains), on grids
    with unequal spacings: starts, weights, gradients, nodes and node volumes agree to 1e-14."""
    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0 + 0.5 * k for k in range(dim)], cells)
    n = 500
    x = grid.lower + rng.uniform(0, 1, (n, dim)) * (grid.upper - grid.lower)
    x[:40] = grid.lower + np.round(rng.uniform(0, 1, (40, dim)) * grid.cells) * grid.spacing
    x[40:50] = grid.upper
    hw = rng.uniform(0.01, max_half_width, (n, dim)) * grid.spacing
    points = gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)
    a_max = float((hw / grid.spacing).max())
    fast = _local_stencil(grid, points, scheme, a_max, compiled=True)
    slow = _local_stencil(grid, points, scheme, a_max, compiled=False)
    assert fast.widths == slow.widths
    np.testing.assert_array_equal(fast.lattice, slow.lattice)
    np.testing.assert_array_equal(fast.nodes, slow.nodes)
    for name in ("weights", "gradients", "node_volume"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape
        assert np.abs(a - b).max() <= 1e-14 * np.abs(b).max(), name
    np.testing.assert_allclose(fast.weights.sum(axis=1), 1.0, rtol=0, atol=1e-14)
