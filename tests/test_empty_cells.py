"""A body inside a larger grid: reactions as the full nodal force balance, rigid motions that
converge in one Newton iteration, collapse named as collapse, and the extension of nodes with
a sliver of support (docs/empty_cells.md)."""

from __future__ import annotations

import numpy as np
import pytest

import gimpx
from gimpx.problems import (
    column_error,
    column_problem,
    cut_schedule,
    self_weight_column,
    vertical_cut,
)


@pytest.mark.parametrize("points_per_cell", [1, 2])
def test_base_reaction_of_a_column_is_its_weight(points_per_cell):
    """The base reaction of the self-weight column equals its weight rho g h l0 (the body
    force on the base nodes included; the internal force alone gives (1 - h/(2 l0)) of it)."""
    problem = column_problem(2, 20, points_per_cell=points_per_cell)
    col = problem.parameters
    record = problem.scene.run().history[-1]
    weight = col["density"] * col["g"] * col["height"] * (col["height"] / 20)
    assert abs(record.reactions["roller_y=0"][1] / weight - 1.0) < 1e-10
    assert abs(record.reactions["roller_y=0"][0]) < 1e-10 * weight


# -- rigid motions inside a larger grid ------------------------------------------------------
E_BLOCK = 1e6


def stabilised(kind: str) -> list:
    """The stabilisation effects of a test case: none, the ghost penalty or the extension."""
    return {"none": [], "ghost": [gimpx.GhostPenalty()],
            "extension": [gimpx.SmallSupportExtension()]}[kind]


def block_in_a_larger_grid(scheme: str, stab: str, finite: bool, motion):
    """A 1.25 x 1.25 elastic block (2x2 points per cell, so that the cells along its right and
    top faces are half full) on the plane y = 1 of a 4 x 3.5 grid (h = 0.5); the block's
    vertices on that plane take the prescribed increment ``motion(x, lam_n, lam)``."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [4.0, 3.5], [8, 7])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([1.0, 1.0], [2.25, 2.25]))
    effects = [gimpx.Dirichlet(1, 1.0, "displacement", components=[0, 1], increment=motion,
                               within=([0.9, 0.9], [2.3, 1.1]))]
    effects += stabilised(stab)
    if finite:
        effects.append(gimpx.FiniteStrain())
    return gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(E_BLOCK, 0.3),
                       effects=effects, scheme=scheme, loading=gimpx.Loading(steps=1))


def translation(x, lam_n, lam):
    return np.tile([0.01, 0.004], (x.shape[0], 1)) * (lam - lam_n)


@pytest.mark.parametrize("finite", [False, True])
@pytest.mark.parametrize("stab", ["none", "ghost", "extension"])
@pytest.mark.parametrize("scheme", ["mpm", "ugimp", "cpgimp"])
def test_rigid_translation_converges_in_one_iteration(scheme, stab, finite):
    """A prescribed translation of 0.01 (0.02 h) in one step is a stress-free solution: Newton
    reaches it in one iteration, with stresses below 1e-8 E, and the points move with it."""
    scene = block_in_a_larger_grid(scheme, stab, finite, translation)
    x0 = scene.points.x.copy()
    solver = scene.run()
    assert solver.history[-1].iterations == 1
    assert np.abs(solver.points.stress).max() < 1e-8 * E_BLOCK
    np.testing.assert_allclose(solver.points.x - x0, np.tile([0.01, 0.004], (x0.shape[0], 1)),
                               atol=1e-12)


CENTRE = np.array([1.625, 1.625])


def rotation(x, lam_n, lam, angle=0.3):
    """The increment of a rigid rotation about the block's centre from angle lam_n to lam
    (times ``angle``), at the current positions x of the vertices."""
    t = angle * (lam - lam_n)
    r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return (x - CENTRE) @ r.T + CENTRE - x


@pytest.mark.parametrize("stab", ["none", "ghost", "extension"])
@pytest.mark.parametrize("scheme", ["mpm", "ugimp", "cpgimp"])
def test_rigid_rotation_at_finite_strain_converges_quadratically(scheme, stab):
    """A rigid rotation by 0.3 rad in one step, prescribed on the block's vertices of one plane:
    Newton converges quadratically, r_k+1 <= 10 r_k^2 once r_k < 0.1 (the observed order
    of the last three residuals above round-off is 1.4-2.5: the first iterations of so large
    a rotation are not yet in the quadratic range), within 6 iterations, to a stress-free
    state (below 1e-8 E) with the points rotated about the centre."""
    scene = block_in_a_larger_grid(scheme, stab, True, rotation)
    x0 = scene.points.x.copy()
    solver = scene.run()
    record = solver.history[-1]
    r = np.array(record.residuals[1:])
    assert record.iterations <= 6
    close = r[:-1] < 0.1
    assert close.sum() >= 2
    assert np.all(r[1:][close] <= 10.0 * r[:-1][close] ** 2)
    assert np.abs(solver.points.stress).max() < 1e-8 * E_BLOCK
    np.testing.assert_allclose(solver.points.x, rotation(x0, 0.0, 1.0) + x0, atol=1e-10)


# -- collapse named as collapse --------------------------------------------------------------
def compressed_block(factors, **solver):
    """A perfectly plastic von Mises block [0, 1]^2 (2x2 points per cell, h = 0.25) in a 2 x 2
    grid, on rollers at x = 0 and y = 0, pressed by a uniform traction q on its top y = 1:
    plane strain with the sides free, so it collapses homogeneously at q = 2 sigma_y / sqrt 3
    (Tresca = von Mises in plane strain). The traction at load factor 1 is 1.5 times that."""
    sigma_y = np.sqrt(3.0)
    q = 1.5 * 2.0 * sigma_y / np.sqrt(3.0)
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [2.0, 2.0], [8, 8])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.0, 1.0]))
    effects = [gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "roller"),
               gimpx.Traction(1, 1.0, [0.0, -q], within=([0.0, 0.9], [1.0, 1.1]))]
    return gimpx.Scene(grid=grid, points=points, material=gimpx.VonMises(1e3, 0.3, sigma_y),
                       effects=effects, loading=gimpx.Loading(factors_=factors),
                       solver=gimpx.SolverSettings(**solver))


def test_collapse_under_load_control_is_named_with_the_last_converged_load_factor():
    """Past the collapse load factor 1/1.5 Newton finds no equilibrium; after the cuts run out
    the error says that the load exceeds the collapse load, gives the last converged load
    factor (within the last cut's increment 0.1 / 2^6 below 2/3) and suggests displacement or
    indirect control."""
    solver = gimpx.Solver(compressed_block([0.5, 0.6, 0.7]))
    with pytest.raises(gimpx.ConvergenceError) as info:
        solver.run()
    message = str(info.value)
    assert "the load exceeds the collapse load" in message
    assert "displacement control" in message and "indirect control" in message
    assert info.value.kind == "collapse"
    assert 2.0 / 3.0 - 0.1 / 64 <= solver.load_factor <= 2.0 / 3.0
    assert f"last converged load factor is {solver.load_factor:g}" in message


def test_a_step_that_only_needs_more_iterations_is_not_called_a_collapse():
    """Below the collapse load with too few Newton iterations allowed: the ordinary advice
    (more steps, more iterations), no collapse."""
    with pytest.raises(gimpx.ConvergenceError) as info:
        compressed_block([0.66], max_iterations=2, max_cuts=1).run()
    assert "collapse" not in str(info.value)
    assert "more max_iterations" in str(info.value)


# -- the extension of small-support nodes ----------------------------------------------------
def test_extension_weights_reproduce_multilinear_fields(rng):
    """The Q1 extrapolation weights of every small node sum to one and reproduce any field
    a + b x + c y + d x y (2D) exactly, and its sources are well-supported nodes."""
    from gimpx.terms.extension import small_support_map

    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [3.0, 2.0], [6, 4])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.25, 1.25]))
    points.x = points.x + 0.06  # domains reach by slivers into the next cells
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    active = stencil.active_nodes(0.0)
    nodes, sources, weights = small_support_map(grid, stencil.node_volume, active, 0.1)
    assert nodes.size > 0
    full = 0.25
    assert np.all(stencil.node_volume[nodes] < 0.1 * full)
    assert np.all(stencil.node_volume[sources] >= 0.1 * full)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-14)
    x = grid.space.tabulate_dof_coordinates()[:, :2]
    a = rng.uniform(-1, 1, 4)
    f = a[0] + a[1] * x[:, 0] + a[2] * x[:, 1] + a[3] * x[:, 0] * x[:, 1]
    np.testing.assert_allclose(np.sum(weights * f[sources], axis=1), f[nodes], atol=1e-12)


def test_extension_bounds_the_condition_number_of_small_cuts():
    """The column with a sliver of material in its top cell (tests/test_ghost_penalty.py):
    with the extension the condition number stays within 2x of the full cell's for delta
    from 1 to 1e-8, and the mean point stress is no farther from the exact -1 (unit load on
    a unit width) than with a full top cell (measured: 4.0 % off with the full cell, 3.2 % to
    2.5 % with the slivers: the small nodes' load is carried by the nodes below, not
    dropped)."""
    from test_ghost_penalty import column_with_a_sliver, condition_number_and_stress

    deltas = [1.0, 1e-1, 1e-2, 1e-4, 1e-6, 1e-8]
    cases = []
    for d in deltas:
        scene = column_with_a_sliver(d, False)
        scene.effects.append(gimpx.SmallSupportExtension())
        cases.append(condition_number_and_stress(scene))
    conditions = np.array([c for c, _ in cases])
    stresses = np.array([s for _, s in cases])
    assert conditions.max() < 2.0 * conditions[0]
    assert np.all(np.abs(stresses + 1.0) <= np.abs(stresses[0] + 1.0) + 1e-3)


def collapse_load(problem) -> float:
    """gamma H / c_u at the last converged step before the load exceeds the collapse load."""
    solver = gimpx.Solver(problem.scene)
    with pytest.raises(gimpx.ConvergenceError, match="exceeds the collapse load"):
        solver.run()
    solver.close()
    return solver.load_factor * problem.parameters["n_max"]


def test_vertical_cut_with_empty_cells_collapses_at_the_fitted_grid_load():
    """The vertical cut (h = H/10, 1 point per cell, uGIMP) with 5 empty cells in front of the
    face and above the top, small-support nodes extended: the collapse load is that of the
    grid that ends at the material, to 3 % (measured: equal, 3.89, on the 0.02 load steps),
    while without stabilisation the linear solver fails at 1.50 (a false collapse) and with
    the ghost penalty (gamma = 0.1) the cut stands beyond 5."""
    factors = cut_schedule(n_coarse=3.5, d_coarse=0.5, d_fine=0.02, n_end=4.2)
    fitted = collapse_load(vertical_cut(10, 1, 0, factors=factors))
    extended = collapse_load(vertical_cut(10, 1, 5, [gimpx.SmallSupportExtension()],
                                          factors=factors))
    assert 3.78 < fitted < 4.0  # about 3.78 (limit analysis), 3.83 the upper bound
    assert abs(extended / fitted - 1.0) < 0.03


def test_extension_leaves_the_elastic_column_with_empty_cells_above_unchanged():
    """The self-weight column (two empty cells above it): the stress error against the
    closed form changes by less than 1e-3 with the extension (measured: 0), and the base
    reaction stays the weight."""
    plain = column_problem(2, 10, steps=4)
    plain.scene.small_supports = "drop"  # no stabilisation
    plain.scene.run()
    extended = column_problem(2, 10, steps=4)
    extended.scene.effects.append(gimpx.SmallSupportExtension())
    record = extended.scene.run().history[-1]
    assert abs(column_error(extended) - column_error(plain)) < 1e-3
    assert abs(record.reactions["roller_y=0"][1] / 8000.0 - 1.0) < 1e-10


@pytest.mark.parametrize(("scheme", "finite"), [("cpgimp", False), ("ugimp", True)])
def test_elastic_column_with_empty_cells_above_matches_the_fitted_grid(scheme, finite):
    """The self-weight column at a large settlement (E = 2e4, four steps: the top settles by
    rho g l0^2 / (2 E) = 2 cells) with the default stabilisation: the same column on the
    fitted grid (it ends at the column's top) and with two empty cells above has the same
    stress error against the closed form (measured: equal to round-off), and that error is
    small (measured 5.60e-3 cpGIMP small strain, 1.128e-2 uGIMP finite strain). The
    material settles away from the empty cells, so they never hold support."""
    errors = []
    for headroom in (0, 2):
        problem = column_problem(2, 10, steps=4, E=2e4, scheme=scheme, headroom=headroom)
        if finite:
            problem.scene.effects.append(gimpx.FiniteStrain())
        problem.scene.run()
        errors.append(column_error(problem))
    assert abs(errors[1] - errors[0]) < 1e-12
    assert errors[0] < (1.2e-2 if finite else 6e-3)


def crest_collapse_load(problem, settlement: float = 0.01) -> float:
    """gamma H / c_u at the last load step before the crest (the top point next to the face)
    settles by more than ``settlement`` H or the run stops (with moving points a mechanism
    that has run can find a new equilibrium in the changed geometry)."""
    scene, cut = problem.scene, problem.parameters
    crest = scene.points.ids[int(np.argmin(np.linalg.norm(
        scene.points.x0 - [cut["face"], cut["height"]], axis=1)))]
    solver = gimpx.Solver(scene)
    load = 0.0
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            solver.advance(float(lam), k)
            if -solver.points.displacement[solver.points.ids == crest, 1].sum() > settlement:
                break
            load = float(lam) * cut["n_max"]
    except (gimpx.ConvergenceError, gimpx.GimpxError):
        pass
    solver.close()
    return load


@pytest.mark.slow
@pytest.mark.parametrize(("cells", "points_per_cell"), [(20, 1), (10, 2), (20, 2)])
def test_vertical_cut_with_empty_cells_refined_and_with_bbar(cells, points_per_cell):
    """h = H/20 with 1 point per cell, and 2x2 points per cell with B-bar at H/10 and H/20:
    with 10 empty cells in front of the face and above the top the collapse load is within
    3 % of the fitted grid's (measured: 3.86 / 3.86, 3.96 / 3.90, 3.88 / 3.84, the fitted
    H/20 2x2 run stopping when a toe point leaves the grid). About 1-2 minutes each."""
    factors = cut_schedule(n_coarse=3.5, d_coarse=0.5, d_fine=0.02, n_end=4.3)
    bbar = [gimpx.BBar()] if points_per_cell > 1 else []
    fitted = crest_collapse_load(vertical_cut(cells, points_per_cell, 0, bbar, factors=factors))
    extended = crest_collapse_load(vertical_cut(cells, points_per_cell, 10, bbar,
                                                factors=factors))
    assert 3.78 < fitted < 4.0
    assert abs(extended / fitted - 1.0) < 0.03


def test_small_supports_setting_is_checked_and_selects_the_extension():
    """The default adds the extension to the run's terms (not to the scene's effects), the
    ghost penalty replaces it, "drop" leaves it out, and an unknown value is refused."""
    scene = self_weight_column(2, 4)
    names = [t.name for t in scene.validate().terms]
    assert "small_support_extension" in names
    assert all(e.name != "small_support_extension" for e in scene.effects)
    scene.effects.append(gimpx.GhostPenalty())
    assert "small_support_extension" not in [t.name for t in scene.validate().terms]
    scene.effects.pop()
    scene.small_supports = "drop"
    assert "small_support_extension" not in [t.name for t in scene.validate().terms]
    scene.small_supports = "glue"
    with pytest.raises(gimpx.GimpxError, match="small_supports 'glue' unknown; use one of "
                                               "extend, drop"):
        scene.validate()


def test_occupied_vertices_are_the_corners_of_cells_holding_a_point_centre():
    """A point at (1.3, 0.6) on a grid of unit cells lies in the cell [1, 2] x [0, 1]: its four
    corners are the occupied vertices, and with ``occupied`` an active node that is not
    one of them is extended whatever its support."""
    from gimpx.terms.extension import occupied_vertices, small_support_map

    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [4.0, 3.0], [4, 3])
    flag = occupied_vertices(grid, np.array([[1.3, 0.6]]))
    x = grid.space.tabulate_dof_coordinates()[:, :2]
    expected = {(1.0, 0.0), (2.0, 0.0), (1.0, 1.0), (2.0, 1.0)}
    got = {tuple(p) for p in np.round(x[flag], 12)}
    assert got == expected
    # a block of points filling [0, 2] x [0, 2] with domains reaching 0.4 into the column
    # x in [2, 3]: the nodes on x = 3 have supports 0.4^2/2 per cell (8 % of a cell: above
    # a threshold of 0.01) but belong to no occupied cell
    points = gimpx.MaterialPoints.seed(grid, 1, 1.0, box=([0.0, 0.0], [2.0, 2.0]))
    points.half_width[:, 0] = 0.5
    points.x[:, 0] += 0.4
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    active = stencil.active_nodes(0.0)
    column = np.isclose(x[:, 0], 3.0) & active
    assert column.any() and np.all(stencil.node_volume[column] > 0.01)
    plain, _, _ = small_support_map(grid, stencil.node_volume, active, 0.01)
    assert not np.isin(np.flatnonzero(column), plain).any()
    occupied = occupied_vertices(grid, points.x)
    nodes, _, weights = small_support_map(grid, stencil.node_volume, active, 0.01, 2, occupied)
    assert set(np.flatnonzero(column)) <= set(nodes)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-14)


def test_secant_predictor_is_exact_for_proportional_linear_loading():
    """Linear elastic column under two equal gravity steps (small strain, fixed points):
    the second step's increment equals the first, so with the secant predictor Newton's
    first iterate is the solution (0 iterations), against one iteration from zero."""
    iterations = {}
    for predictor in ("zero", "secant"):
        problem = column_problem(2, 10, steps=2)
        problem.scene.move_points = False
        problem.scene.solver.predictor = predictor
        history = problem.scene.run().history
        iterations[predictor] = history[-1].iterations
    assert iterations == {"zero": 1, "secant": 0}


def test_solver_settings_check_line_search_and_predictor():
    """Bad line_search or predictor values give one clear message."""
    with pytest.raises(gimpx.GimpxError, match="line_search"):
        gimpx.SolverSettings(line_search=-1).check()
    with pytest.raises(gimpx.GimpxError, match="predictor must be 'zero' or 'secant'"):
        gimpx.SolverSettings(predictor="linear").check()


def test_damp_takes_a_fraction_of_the_last_correction():
    """damp: du = du_prev + alpha a on free dofs, alpha of the way to the targets on the
    prescribed dofs, load factor lam_prev + alpha (lam_full - lam_prev) (hand values)."""
    from types import SimpleNamespace

    from gimpx.solver.newton import damp
    from gimpx.terms.base import Iterate

    du_prev = np.array([[0.0, 1.0], [2.0, 3.0]])
    a = np.array([[4.0, -2.0], [1.0, 1.0]])
    system = SimpleNamespace(dofs=np.array([1]), target=np.array([5.0]))
    it = Iterate(np.zeros((2, 2)))
    lam = damp(it, (du_prev, a, None, None, (1.0, 3.0), 0.0), 0.25, system)
    np.testing.assert_array_equal(it.du, [[1.0, 2.0], [2.25, 3.25]])
    assert lam == 1.5
