"""The jump of the B-bar / F-bar group averages when a point enters another stencil group,
and the solver's measure of the out-of-balance force it leaves (Solver.start_imbalance):
the cause of the stop of the footing of particles near a penetration of one cell
(demos/footing_penetration.py)."""

import numpy as np
import pytest

import gimpx
from gimpx.kinematics.fbar import FBAR_J
from gimpx.solver import Solver
from gimpx.stencil import build_stencil
from gimpx.terms.base import StepData

K_BULK = 1e3 / (3.0 * (1.0 - 2.0 * 0.3))  # the bulk modulus of E = 1e3, nu = 0.3


def boxed_block(finite: bool, options: dict | bool | None = None) -> Solver:
    """A unit block of 4 x 4 cells, 2 x 2 points per cell, fixed on its four sides, B-bar
    (F-bar with ``finite``) with ``options`` (default: the defaults; False: neither),
    cpGIMP, after one (trivial) converged step."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [4, 4])
    points = gimpx.MaterialPoints.seed(grid, 2, 0.0)
    effects = [gimpx.Dirichlet(a, p, "fixed") for a in (0, 1) for p in (0.0, 1.0)]
    if options is not False:
        effects.append(gimpx.BBar(**(options or {})))
    if finite:
        effects.append(gimpx.FiniteStrain())
    scene = gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(1e3, 0.3),
                        effects=effects, scheme="cpgimp")
    solver = Solver(scene)
    solver.advance(1.0, 1)
    return solver


def hydrostatic(solver: Solver, pressure: np.ndarray) -> None:
    """Give the points the stress -p I through their elastic state (small strain: the strain
    -p / (3 K) I; finite strain: b^e = J^(2/3) I with ln J = -p / K, and det(F_bar) = J, or
    without F-bar det(F) = J)."""
    p = solver.points
    if solver.scene.finite_strain:
        J = np.exp(-pressure / K_BULK)
        p.be = J[:, None, None] ** (2.0 / 3.0) * np.eye(3)
        p.F = np.broadcast_to(np.eye(3), (p.count, 3, 3)).copy()
        if FBAR_J in p.state:
            p.state[FBAR_J] = J
        else:  # without F-bar the stress is tau / det(F): a plane F with det(F) = J
            p.F[:, :2, :2] *= np.sqrt(J)[:, None, None]
    else:
        p.strain = (-pressure / (3.0 * K_BULK))[:, None, None] * np.eye(3)
    p.stress = -pressure[:, None, None] * np.eye(3)


def bbar_reference(solver: Solver, pressure: np.ndarray) -> float:
    """|f_free| / |f| of the B-bar force of a hydrostatic stress, by hand: sigma G +
    tr(sigma)/3 (Gbar - G) = -p Gbar, Gbar the volume mean of G over the points whose
    stencils start at the same node; free dofs: the 3 x 3 interior nodes."""
    grid, p = solver.grid, solver.points
    stencil = build_stencil(grid, p, "cpgimp")
    start = stencil.lattice[:, 0]
    gbar = np.empty_like(stencil.gradients)
    for s in np.unique(start):
        m = start == s
        gbar[m] = np.einsum("p,pad->ad", p.volume[m], stencil.gradients[m]) / p.volume[m].sum()
    f = np.zeros((stencil.node_volume.size, 2))
    np.add.at(f, stencil.nodes.ravel(),
              (-(p.volume * pressure)[:, None, None] * gbar).reshape(-1, 2))
    x = grid.space.tabulate_dof_coordinates()[:, :2]
    interior = np.all((x > 1e-9) & (x < 1.0 - 1e-9), axis=1)
    return float(np.linalg.norm(f[interior]) / np.linalg.norm(f))


def cross_a_grid_line(solver: Solver, fraction: float = 0.1) -> int:
    """Move the point of the bottom row of cell (1, 1) down by ``fraction`` of its half-width,
    so that its domain crosses the grid line y = 0.25 and its stencil starts one node lower
    (another group); returns its index."""
    p = solver.points
    i = int(np.argmin(np.linalg.norm(p.x - [0.3125, 0.3125], axis=1)))
    p.x = p.x.copy()
    p.x[i, 1] -= fraction * p.half_width[i, 1]
    return i


@pytest.mark.parametrize("finite", [False, True])
def test_a_uniform_pressure_does_not_notice_the_groups(finite):
    """-p Gbar summed over a group is -p sum v G: with one pressure everywhere the force is
    the standard one, in equilibrium at the interior nodes of the undisturbed tiling (the
    partition of unity), so that no grouping puts it out of balance."""
    solver = boxed_block(finite)
    hydrostatic(solver, np.full(solver.points.count, 2.0))
    assert solver.start_imbalance() < 1e-9
    assert bbar_reference(solver, np.full(solver.points.count, 2.0)) < 1e-9


@pytest.mark.parametrize("finite", [False, True])
def test_a_point_entering_another_group_carries_the_pressure_jump(finite):
    """A pressure that differs between the groups (p = 1 + 10 y) is in balance neither before
    nor after; moving one point into the group below changes the measured imbalance as the
    by-hand B-bar force -p Gbar does (at small strain exactly; F-bar's force is v sigma G
    with det(F_bar) the group mean, and the stress follows the mean J of the group), and the
    B-bar term names the point that changed its group."""
    solver = boxed_block(finite)
    pressure = 1.0 + 10.0 * solver.points.x[:, 1]
    hydrostatic(solver, pressure)
    before = solver.start_imbalance()
    if not finite:
        assert before == pytest.approx(bbar_reference(solver, pressure), rel=1e-9)
    cross_a_grid_line(solver)
    after = solver.start_imbalance()
    if not finite:
        assert after == pytest.approx(bbar_reference(solver, pressure), rel=1e-9)
    assert abs(after - before) > 1e-3  # one point of 64 moved by 1/80 of a cell
    grid, points = solver.grid, solver.points
    stencil = build_stencil(grid, points, "cpgimp")
    data = StepData(2, grid, points, stencil, stencil.active_nodes(0.0), solver.material)
    bbar = next(t for t in solver.terms if isinstance(t, gimpx.BBar))
    cause = bbar.diagnose(data)
    assert cause is not None and cause.startswith("1 point(s) entered other stencil groups")
    assert ("F-bar" in cause) == finite


@pytest.mark.parametrize("patch", ["cell", "nodal"])
@pytest.mark.parametrize("average", ["step", "total", "small strain"])
def test_a_projected_patch_does_not_jump_when_a_point_enters_another_group(patch, average):
    """Over ``patch = "cell"`` or ``"nodal"`` (B-bar at small strain, F-bar with either
    average at finite strain) the imbalance at the start of a step
    changes with the length of a point's move across a grid line (continuous in the
    positions), where the group mean jumps by as much for a move 100 times shorter, and the
    B-bar term names no cause. With the step's average a step starts from the projection of
    det(dF) = 1, which is 1 (a point's weights sum to one): the imbalance is that of the
    standard force of the converged stresses, the run without F-bar's."""
    finite = average != "small strain"
    options = {"patch": patch, "fbar_average": average} if finite else {"patch": patch}
    pressure = None
    runs: dict = {}
    for name, opts in (("projected", options), ("plain", False), ("group", {})):
        solver = boxed_block(finite, opts)
        pressure = 1.0 + 10.0 * solver.points.x[:, 1] if pressure is None else pressure
        hydrostatic(solver, pressure)
        runs[name] = solver
    before = {a: s.start_imbalance() for a, s in runs.items()}
    if average == "step":
        assert before["projected"] == pytest.approx(before["plain"], rel=1e-12)
    change = {}
    for fraction in (1e-2, 1e-3):
        moved = {}
        for name, solver in runs.items():
            x = solver.points.x
            cross_a_grid_line(solver, fraction)
            moved[name] = solver.start_imbalance()
            solver.points.x = x
        if average == "step":
            assert moved["projected"] == pytest.approx(moved["plain"], rel=1e-12)
        change[fraction] = {a: abs(moved[a] - before[a]) for a in runs}
    # the projected patch changes in proportion to the move; the group mean jumps
    assert change[1e-3]["projected"] < 0.2 * change[1e-2]["projected"]
    assert change[1e-3]["group"] > 100.0 * change[1e-3]["projected"]
    solver = runs["projected"]
    cross_a_grid_line(solver, 1e-3)
    grid, points = solver.grid, solver.points
    stencil = build_stencil(grid, points, "cpgimp")
    data = StepData(2, grid, points, stencil, stencil.active_nodes(0.0), solver.material)
    bbar = next(t for t in solver.terms if isinstance(t, gimpx.BBar))
    assert bbar.diagnose(data) is None


def test_a_converged_state_that_did_not_move_is_in_balance():
    """Without a move the next step's stencils are the last ones: the converged residual."""
    solver = boxed_block(False)
    assert solver.start_imbalance() < 1e-9


def test_a_footing_over_cells_pushed_to_one_width_keeps_its_plateau():
    """The rigid rough footing of particles of demos/footing_penetration.py on its coarsest
    grid (h = B/4, 2 x 2 points per cell, cpGIMP, Hencky finite strain, moving points,
    the line search), 120 steps to a penetration of one footing width B. Over the stencil
    groups F-bar loses its balance where points beside the footing's edge change groups:
    q collapses (6.87 -> 4.6 c_u) and points invert at 0.18 B. Over the grid cells
    (``patch = "cell"``) the run reaches 1 B with q / c_u between 6.51 and 7.08
    (measured) and no cut."""
    from gimpx.problems import penetrating_footing, run_penetrating_footing

    def run(patch: str, penetration: float, steps: int) -> dict:
        problem = penetrating_footing(2, steps=steps, penetration=penetration,
                                      finite_strain=True, line_search=4, patch=patch)
        return run_penetrating_footing(problem)[1]

    group = run("group", 0.25, 30)
    assert group["failure"] is not None and group["penetration"][-1] < 0.25
    cell = run("cell", 1.0, 120)
    assert cell["failure"] is None and cell["penetration"][-1] == pytest.approx(1.0)
    q = np.array(cell["q"][1:])
    assert 6.45 < q.min() and q.max() < 7.15
    assert sum(cell["cuts"]) == 0
