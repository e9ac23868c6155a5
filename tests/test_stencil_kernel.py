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
    # the weighed nodes' bits: each pass's from its own values, and the same in both
    for stencil in (fast, slow):
        nonzero = (stencil.weights != 0) | np.any(stencil.gradients != 0, axis=2)
        bits = (stencil.active[:, None] >> np.arange(nonzero.shape[1])) & 1
        np.testing.assert_array_equal(bits.astype(bool), nonzero)
    np.testing.assert_array_equal(fast.active, slow.active)
    for name in ("weights", "gradients", "node_volume"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape
        assert np.abs(a - b).max() <= 1e-14 * np.abs(b).max(), name
    np.testing.assert_allclose(fast.weights.sum(axis=1), 1.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("dim, nn, k", [(1, 3, 1), (2, 4, 2), (2, 9, 2), (2, 9, 3),
                                         (3, 8, 3), (3, 27, 3), (3, 27, 1)])
def test_compiled_point_gradient_equals_the_numpy_reference(rng, dim, nn, k):
    """sum_a u[nodes[p, a], k] dS_a/dx_j: the compiled pass against the einsum reference,
    for repeated and scattered nodes, to 1e-15 of the largest entry."""
    from gimpx.stencil import point_gradient, point_gradient_numpy

    n, n_nodes = 300, 50
    gradients = rng.standard_normal((n, nn, dim))
    nodes = rng.integers(0, n_nodes, (n, nn))
    nodal = rng.standard_normal((n_nodes, k))
    fast = point_gradient(gradients, nodes, nodal, compiled=True)
    slow = point_gradient_numpy(gradients, nodes, nodal)
    assert fast.shape == slow.shape == (n, k, dim)
    assert np.abs(fast - slow).max() <= 1e-15 * np.abs(slow).max()
    # an independent check of one entry
    p = 7
    expect = sum(nodal[nodes[p, a], 0] * gradients[p, a, dim - 1] for a in range(nn))
    assert abs(fast[p, 0, dim - 1] - expect) <= 1e-14 * max(1.0, abs(expect))


def test_compiled_point_scans_equal_the_numpy_checks(rng):
    """Above the compiled size: a point outside the grid or not finite, and a GIMP point
    without a positive half-width, raise the numpy path's errors; the largest half-width in
    cells equals numpy's max, NaN included."""
    from gimpx.stencil import largest_half_width

    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [2.0, 1.0], [8, 4])
    n = 2500
    x = grid.lower + rng.uniform(0, 1, (n, 2)) * (grid.upper - grid.lower)
    hw = rng.uniform(0.01, 0.3, (n, 2)) * grid.spacing
    ok = gimpx.MaterialPoints(x=x, half_width=hw, volume=1.0, mass=1.0)
    gimpx.build_stencil(grid, ok, "ugimp")  # inside, up to the boundary
    for bad in (2.0 + 1e-6, np.nan, np.inf):
        y = x.copy()
        y[1234, 0] = bad
        with pytest.raises(gimpx.GimpxError, match="1 material point"):
            gimpx.build_stencil(grid, gimpx.MaterialPoints(x=y, half_width=hw, volume=1.0,
                                                           mass=1.0), "ugimp")
    flat = hw.copy()
    flat[17, 1] = 0.0
    with pytest.raises(gimpx.GimpxError, match="positive domain half-widths"):
        gimpx.build_stencil(grid, gimpx.MaterialPoints(x=x, half_width=flat, volume=1.0,
                                                       mass=1.0), "ugimp")
    for h in (hw, flat, np.zeros((0, 2))):
        assert largest_half_width(h, grid.spacing, True) == largest_half_width(
            h, grid.spacing, False)
    h = hw.copy()
    h[5, 0] = np.nan
    assert np.isnan(largest_half_width(h, grid.spacing, True))


def _random_points(rng, grid, n, max_half_width):
    dim = grid.dim
    x = grid.lower + rng.uniform(0, 1, (n, dim)) * (grid.upper - grid.lower)
    hw = rng.uniform(0.01, max_half_width, (n, dim)) * grid.spacing
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)


@pytest.mark.parametrize("cells, scheme", [([7, 6], "ugimp"), ([4, 3, 4], "mpm")])
def test_a_recycled_stencil_hands_over_its_arrays_and_gives_a_fresh_build(rng, cells,
                                                                            scheme):
    """build_stencil(recycle=old) writes the new stencil into old's arrays of the right
    shapes: the result equals a fresh build bit for bit, the arrays are old's own objects,
    and old keeps empty ones (a late read fails instead of seeing the new values). Arrays of
    another shape, or views of other arrays, are not taken."""
    from gimpx.dispatch import compiled_at_every_size

    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    names = ("weights", "gradients", "nodes", "first", "active")
    with compiled_at_every_size():
        old = gimpx.build_stencil(grid, _random_points(rng, grid, 300, 0.4), scheme)
        memory = {name: getattr(old, name) for name in names}
        points = _random_points(rng, grid, 300, 0.4)
        new = gimpx.build_stencil(grid, points, scheme, recycle=old)
        fresh = gimpx.build_stencil(grid, points, scheme)
        for name in names:
            assert getattr(new, name) is memory[name], name
            assert getattr(old, name).shape[0] == 0, name
            np.testing.assert_array_equal(getattr(new, name), getattr(fresh, name))
        np.testing.assert_array_equal(new.node_volume, fresh.node_volume)
        # another point count: nothing is taken and the recycled stencil is left as it was
        other = gimpx.build_stencil(grid, _random_points(rng, grid, 200, 0.4), scheme,
                                    recycle=fresh)
        for name in names:
            assert getattr(other, name) is not getattr(fresh, name)
            assert getattr(fresh, name).shape[0] == 300
        # a view (a stencil of a subset) writes through to its base: not taken
        whole = gimpx.build_stencil(grid, _random_points(rng, grid, 400, 0.4), scheme)
        whole.weights = whole.weights[:300]
        view = whole.weights
        again = gimpx.build_stencil(grid, points, scheme, recycle=whole)
        assert again.weights is not view and whole.weights is view
        np.testing.assert_array_equal(again.weights, fresh.weights)


def test_runs_that_recycle_the_last_steps_stencil_equal_runs_that_do_not(monkeypatch):
    """The solver builds each load step's stencil into the last attempt's arrays. With the
    compiled passes at every size (where recycling happens), a moving-point uGIMP column that
    keeps its pattern (stiff) and one whose points change groups in every step (soft, with
    the pattern rebuilt) give bit for bit the positions, stresses and iterations of runs
    that build every stencil anew."""
    import gimpx.solver.driver as driver
    from gimpx.dispatch import compiled_at_every_size
    from gimpx.problems import self_weight_column

    fresh_build = driver.build_stencil
    taken = []

    def counting(grid, points, scheme, recycle=None):
        before = None if recycle is None else recycle.weights
        stencil = fresh_build(grid, points, scheme, recycle=recycle)
        taken.append(before is not None and stencil.weights is before)  # really handed over
        return stencil

    def run(E: float, recycle: bool):
        build = counting if recycle else (
            lambda grid, points, scheme, recycle=None: fresh_build(grid, points, scheme))
        monkeypatch.setattr(driver, "build_stencil", build)
        solver = gimpx.Solver(self_weight_column(2, 12, E=E, steps=6,
                                                 scheme="ugimp").validate())
        solver.run()
        solver.close()
        return solver

    with compiled_at_every_size():
        for E in (1e6, 3e4):
            taken.clear()
            kept, anew = run(E, True), run(E, False)
            assert sum(taken) >= len(kept.history) - 1 > 0
            assert kept.pattern_reuses == anew.pattern_reuses
            np.testing.assert_array_equal(kept.points.x, anew.points.x)
            np.testing.assert_array_equal(kept.points.stress, anew.points.stress)
            for a, b in zip(kept.history, anew.history, strict=True):
                assert a.iterations == b.iterations and a.reactions == b.reactions
