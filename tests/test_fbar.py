"""F-bar (the finite-strain counterpart of B-bar): selection by ``bbar`` + ``finite_strain``,
the homogeneous patch test against the closed-form Hencky stress, the group coupling of the
tangent against central differences of the internal force, and the update's limits."""

import numpy as np
import pytest

import gimpx
from gimpx.assembly import StencilAssembler
from gimpx.kinematics.fbar import FBAR_J, fbar_coupling, fbar_update, group_mean_numpy
from gimpx.kinematics.hencky import hencky_update
from gimpx.terms import Iterate, StepData, Tangent


def test_bbar_with_finite_strain_selects_fbar():
    """The ``bbar`` effect means B-bar at small strain and F-bar with ``finite_strain``
    (before: the combination was refused)."""
    from gimpx.problems import strip_footing

    scene = strip_footing(2, 2, steps=2).scene
    scene.effects.append(gimpx.BBar())
    assert scene.validate().internal.operator.name == "bbar"
    scene.effects.append(gimpx.FiniteStrain())
    assert scene.validate().internal.operator.name == "fbar"


def test_fbar_from_toml_and_its_refusals(tmp_path):
    text = """
[grid]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cells = [2, 2]

[[body]]
points_per_cell = 2
density = 0.0

[material]
type = "linear_elastic"
E = 1.0e3
nu = 0.499

[[effects]]
type = "dirichlet"
axis = 1
position = 0.0
kind = "fixed"

[[effects]]
type = "finite_strain"

[[effects]]
type = "bbar"
"""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    assert gimpx.Scene.from_toml(path).validate().internal.operator.name == "fbar"
    op = gimpx.kinematics.FBarOperator()
    with pytest.raises(gimpx.GimpxError, match="at small strain use B-bar"):
        op.strain(None, None)
    with pytest.raises(gimpx.GimpxError, match="unknown F-bar split 'xy'; use one of 3d"):
        gimpx.BBar(fbar_split="xy")
    with pytest.raises(gimpx.GimpxError, match="'plane' is offered with fbar_average = 'step'"):
        gimpx.BBar(fbar_split="plane")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('type = "bbar"', 'type = "bbar"\nfbar_average = "all"'))
    with pytest.raises(gimpx.GimpxError, match="unknown F-bar average 'all'"):
        gimpx.Scene.from_toml(bad)
    with pytest.raises(gimpx.GimpxError, match="unknown F-bar patch 'ring'; use one of group, "
                       "cell, nodal"):
        gimpx.BBar(patch="ring")
    good = tmp_path / "cell.toml"
    good.write_text(text.replace('type = "bbar"', 'type = "bbar"\npatch = "cell"'))
    assert gimpx.Scene.from_toml(good).validate().internal.operator.patch == "cell"


def test_projected_patches_refuse_several_processes():
    """The cell and nodal patches sum over the points of one process only: on several the
    scene is refused before the run, at small and finite strain (and the operators refuse a
    step), naming the choice that runs in parallel."""
    from types import SimpleNamespace

    from gimpx.kinematics import FBarOperator
    from gimpx.kinematics.bbar import BBarOperator

    several = SimpleNamespace(size=2)
    points = SimpleNamespace(volume=np.ones(1), F=np.eye(3)[None])
    for patch in ("cell", "nodal"):
        for finite in (True, False):
            scene = SimpleNamespace(grid=SimpleNamespace(dim=2, comm=several),
                                    material=None, effects=[], finite_strain=finite)
            with pytest.raises(gimpx.GimpxError, match=f"patch = '{patch}' runs on one "
                               "process: run without mpiexec, or use patch = 'group'"):
                gimpx.BBar(patch=patch).check(scene)
        step = SimpleNamespace(stencil=object(), grid=scene.grid, points=points)
        for operator in (FBarOperator(patch=patch), BBarOperator(patch=patch)):
            with pytest.raises(gimpx.GimpxError, match="runs on one process"):
                operator.projection(step)


def tiling(rng, dim: int, n: int) -> gimpx.MaterialPoints:
    """Points whose domains tile the unit box: a random tensor tiling with n per axis."""
    edges = [np.r_[0.0, np.sort(rng.uniform(0.0, 1.0, n - 1)), 1.0] for _ in range(dim)]
    centres = [0.5 * (e[1:] + e[:-1]) for e in edges]
    halves = [0.5 * (e[1:] - e[:-1]) for e in edges]
    x = np.stack(np.meshgrid(*centres, indexing="ij"), -1).reshape(-1, dim)
    hw = np.stack(np.meshgrid(*halves, indexing="ij"), -1).reshape(-1, dim)
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=np.prod(2 * hw, axis=1), mass=0.0)


def homogeneous_run(rng, F: np.ndarray, fbar: bool) -> tuple:
    """The unit box (random tiling, several points per cell, uGIMP, nu = 0.45) inside a
    larger grid, its whole boundary moved by u = (F - I) X in one load step."""
    dim = F.shape[0]
    grid = gimpx.BackgroundGrid.box([-1.0] * dim, [2.0] * dim, [9 if dim == 2 else 6] * dim)
    points = tiling(rng, dim, 7 if dim == 2 else 4)
    box = ([0.0] * dim, [1.0] * dim)
    effects = [gimpx.Dirichlet(a, p, "displacement", components=range(dim),
                               value=lambda x: x @ (F - np.eye(dim)).T, within=box)
               for a in range(dim) for p in (0.0, 1.0)] + [gimpx.FiniteStrain()]
    if fbar:
        effects.append(gimpx.BBar())
    material = gimpx.LinearElastic(1e3, 0.45)
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects)
    return scene.run().points, material


@pytest.mark.parametrize("dim", [2, 3])
def test_fbar_homogeneous_deformation_is_the_hencky_result(rng, dim):
    """A homogeneous finite deformation (stretches 0.8-0.9 with shear, det F = 0.71 in 2D):
    every point has the closed-form Hencky stress sigma = (lam tr(eps) I + 2 mu eps) / J,
    eps = 1/2 log(F F^T), with and without F-bar."""
    F = np.array([[0.9, 0.15, 0.0], [0.05, 0.8, 0.1], [-0.05, 0.1, 0.85]])[:dim, :dim]
    F3 = np.eye(3)
    F3[:dim, :dim] = F
    lam_b, q = np.linalg.eigh(F3 @ F3.T)
    eps = q @ np.diag(0.5 * np.log(lam_b)) @ q.T
    E, nu = 1e3, 0.45
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    exact = (lam * np.trace(eps) * np.eye(3) + 2.0 * mu * eps) / np.linalg.det(F3)
    for fbar in (False, True):
        points, _ = homogeneous_run(rng, F, fbar)
        assert np.abs(points.F - F3).max() < 1e-10
        assert np.abs(points.stress - exact).max() < 1e-9 * np.abs(exact).max()
        if fbar:
            np.testing.assert_allclose(points.state[FBAR_J], np.linalg.det(F), rtol=1e-10)


def fbar_system(material, dim: int, scheme: str, options: dict, ppc: int = 2,
                committed: bool = True, amplitude: float = 1.0, finite: bool = True):
    """A solver on a 3^d grid (2x2 points per cell, bbar with ``options``, and finite_strain
    when ``finite``: F-bar), after one committed step when ``committed``; returns the step
    data of the next step (its matrix with the operator's dof pairs beyond the stencil
    pairs), the internal-force term and a function (du -> force, iterate)."""
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, [3] * dim)
    points = gimpx.MaterialPoints.seed(grid, ppc, 0.0)
    top = dim - 1
    effects = [gimpx.Dirichlet(top, 0.0, "fixed"),
               gimpx.Dirichlet(top, 1.0, "displacement", components=range(dim),
                               value=lambda x: amplitude * (0.04 * np.sin(3.0 * x) - 0.02)),
               gimpx.BBar(**options)] + ([gimpx.FiniteStrain()] if finite else [])
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                        scheme=scheme)
    solver = gimpx.Solver(scene.validate())
    if committed:
        solver.advance(1.0, 1)
    grid, points = solver.grid, solver.points
    stencil = gimpx.build_stencil(grid, points, scheme)
    data = StepData(2, grid, points, stencil, stencil.active_nodes(0.0), solver.material)
    term = solver.scene.internal
    data.assembler = StencilAssembler(grid, stencil, wide=term.tangent_pattern(data))
    if finite:
        assert term.operator.name == "fbar"
        assert term.operator.split == options.get("fbar_split", "3d")
        assert term.operator.average == options.get("fbar_average", "total")

    def force(du):
        it = Iterate(du)
        term.evaluate(data, it)
        return term.operator.force(data, it.trial), it

    return data, term, force


@pytest.mark.parametrize("case, options", [
    ("2d_von_mises_ugimp", {}), ("2d_elastic_cpgimp", {}), ("3d_elastic_ugimp", {}),
    ("2d_von_mises_ugimp", {"fbar_split": "plane", "fbar_average": "step"}),
    ("2d_von_mises_ugimp", {"fbar_average": "step"}),
    ("3d_elastic_ugimp", {"fbar_average": "step"}),
    ("2d_von_mises_ugimp", {"patch": "cell"}),
    ("2d_von_mises_cpgimp", {"patch": "cell", "fbar_average": "step"}),
    ("2d_elastic_cpgimp", {"patch": "cell"}),
    ("2d_elastic_mpm", {"patch": "cell", "fbar_average": "step"}),
    ("3d_elastic_cpgimp", {"patch": "cell"}),
    ("2d_von_mises_ugimp", {"patch": "nodal", "fbar_average": "step"}),
    ("2d_von_mises_cpgimp", {"patch": "nodal"}),
    ("2d_elastic_mpm", {"patch": "nodal"}),
    ("3d_elastic_ugimp", {"patch": "nodal", "fbar_average": "step"})])
def test_fbar_tangent_against_central_differences(rng, case, options):
    """K v against central differences of the internal force (h = 1e-6) at a finite
    increment (strains of ~10 %) from a committed state with det(F_bar) != det(F): relative
    error below 1e-6; without the group coupling the error is of order one."""
    dim = 3 if case.startswith("3d") else 2
    material = (gimpx.VonMises(1e3, 0.45, 5.0) if "von_mises" in case
                else gimpx.LinearElastic(1e3, 0.49))
    scheme = case.rsplit("_", 1)[1]
    # (one constraint per cell over 3 x 3 cells nearly locks the committed step's plastic
    # flow, where the stencil groups merge the boundary cells: a gentler step for it)
    amplitude = 0.5 if options.get("patch") == "cell" and "von_mises" in case else 1.0
    data, term, force = fbar_system(material, dim, scheme, options, amplitude=amplitude)
    asm = data.assembler
    points = data.points
    assert np.abs(points.state[FBAR_J] - np.linalg.det(points.F)).max() > 1e-4
    # a group whose points came from different groups: det(F_bar_n) differs within it
    points.state[FBAR_J] = points.state[FBAR_J] * rng.uniform(0.99, 1.01, points.count)
    du = rng.uniform(-0.03, 0.03, (asm.n_nodes, dim))
    _, it = force(du)
    if "von_mises" in case:
        assert np.all(it.trial.state["eq_plastic_strain"] > points.state["eq_plastic_strain"])
    k = Tangent()
    term.tangent(data, it, k)
    K = asm.assemble_matrix(k.displacement, np.zeros(asm.n_owned_nodes * dim), wide=k.wide)
    K = asm.local_dense(K)
    v = rng.uniform(-1.0, 1.0, (asm.n_nodes, dim)).ravel()
    h = 1e-6
    fd = (force(du + h * v.reshape(-1, dim))[0] - force(du - h * v.reshape(-1, dim))[0]).ravel()
    fd /= 2 * h
    error = np.abs(K @ v - fd).max() / np.abs(fd).max()
    assert error < 1e-6, error
    # the coupling matters: the standard stiffness alone is far off
    blocks = asm.group_stiffness(it.trial.gradients, it.trial.tangent, it.trial.volume)
    K0 = asm.assemble_matrix(blocks, np.zeros(asm.n_owned_nodes * dim))
    K0 = asm.local_dense(K0)
    assert np.abs(K0 @ v - fd).max() / np.abs(fd).max() > 1e-2
    asm.destroy()


def test_fbar_update_limits(rng):
    """A homogeneous increment, or groups of one point, give exactly the Hencky update; a
    group's det(F_bar) increment is its volume-weighted mean of det(dF), and the in-plane
    exponent 1/2 keeps dF_zz = 1 (plane strain)."""
    material = gimpx.VonMises(1e3, 0.3, 2.0)
    n, nn, dim = 6, 9, 2
    G_n = rng.normal(size=(n, nn, dim))
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    v_n = rng.uniform(0.5, 2.0, n)
    state = material.initial_state(n)
    order, starts = np.arange(n), np.array([0, 3, n])
    grad = np.broadcast_to(0.1 * rng.normal(size=(dim, dim)), (n, dim, dim)).copy()
    ref = hencky_update(material, grad, G_n, F_n, F_n, v_n, state, dim)
    fs, mean_g, q = fbar_update(material, grad, G_n, F_n, F_n, v_n, state, dim, order, starts)
    for name in ("stress", "tangent", "gradients", "volume", "F", "be"):
        np.testing.assert_allclose(getattr(fs, name), getattr(ref, name), rtol=1e-12,
                                   atol=1e-12 * np.abs(getattr(ref, name)).max())
    # each point its own group: nothing changes for any increment
    grad = 0.1 * rng.normal(size=(n, dim, dim))
    ref = hencky_update(material, grad, G_n, F_n, F_n, v_n, state, dim)
    fs, mean_g, q = fbar_update(material, grad, G_n, F_n, F_n, v_n, state, dim, order,
                                np.arange(n + 1))
    np.testing.assert_allclose(fs.stress, ref.stress, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mean_g, fs.gradients, rtol=1e-13)
    coupling = fbar_coupling(fs.gradients, mean_g, q, fs.volume, order, np.arange(n + 1))
    assert np.abs(coupling).max() < 1e-14 * np.abs(q).max()
    # chunks that cut a group give the same sums as one pass: U^T W per group by hand
    w = rng.uniform(0.5, 2.0, n)
    g = rng.normal(size=(n, nn, dim))
    mean_g = g + rng.normal(size=(n, nn, dim))
    mixed = np.array([4, 0, 2, 5, 1, 3])
    u = np.einsum("paj,pij->pai", g, q).reshape(n, -1) * w[:, None]
    dw = (mean_g - g).reshape(n, -1)
    for chunk in (1, 2, 4096):
        sums = fbar_coupling(g, mean_g, q, w, mixed, starts, chunk=chunk)
        np.testing.assert_allclose(sums[0], u[[4, 0, 2]].T @ dw[[4, 0, 2]], rtol=1e-12)
        np.testing.assert_allclose(sums[1], u[[5, 1, 3]].T @ dw[[5, 1, 3]], rtol=1e-12)
    # two groups of three: det(F_bar) = the v_n-weighted mean of det(dF) over each
    fs, *_ = fbar_update(material, grad, G_n, F_n, F_n, v_n, state, dim, order, starts)
    j = np.linalg.det(np.eye(2) + grad)
    for lo, hi in ((0, 3), (3, 6)):
        mean = np.sum(v_n[lo:hi] * j[lo:hi]) / np.sum(v_n[lo:hi])
        np.testing.assert_allclose(fs.state[FBAR_J][lo:hi], mean, rtol=1e-13)
    b = fs.be
    np.testing.assert_allclose(b[:, 2, :2], 0.0, atol=1e-14)
    # the actual motion: F = dF F_n and v = det(dF) v_n
    np.testing.assert_allclose(fs.volume, j * v_n, rtol=1e-13)
    np.testing.assert_allclose(fs.F[:, :2, :2], np.eye(2) + grad, rtol=1e-13)
    np.testing.assert_allclose(fs.F[:, 2, 2], 1.0)
    # the group mean against a hand sum
    values = rng.normal(size=(n, 2))
    mean = group_mean_numpy(values, v_n, np.array([5, 1, 0, 2, 3, 4]), np.array([0, 2, n]))
    np.testing.assert_allclose(mean[1], (v_n[5] * values[5] + v_n[1] * values[1])
                               / (v_n[5] + v_n[1]))
    with pytest.raises(gimpx.ConvergenceError, match="inverted in the step"):
        bad = grad.copy()
        bad[0] = -2.0 * np.eye(2)
        bad[0, 0, 0] = 0.0
        fbar_update(material, bad, G_n, F_n, F_n, v_n, state, dim, order, starts)


def test_fbar_unlocks_a_nearly_incompressible_cantilever():
    """The cantilever of demos/fbar_locking.py (nu = 0.499, finite strain, 2 x 2 points per
    cell, cpGIMP, k = 1) against the elastica: measured tip deflection over the elastica's
    at t/h = 2 and 4: without F-bar 0.072 and 0.478 (locked), with F-bar 0.960 and 0.9993."""
    from gimpx.problems import incompressible_cantilever

    ratio = {}
    for n in (2, 4):
        for fbar in (False, True):
            row = incompressible_cantilever(n, 2, fbar)
            ratio[n, fbar] = row["dv"] / row["dv_elastica"]
    assert ratio[2, False] < 0.1 and ratio[4, False] < 0.5
    assert abs(ratio[2, True] - 1.0) < 0.045
    assert abs(ratio[4, True] - 1.0) < 0.002


@pytest.mark.parametrize("patch", ["group", "cell"])
def test_fbar_footing_reaches_the_bbar_limit_load(patch):
    """Prandtl's smooth footing (von Mises, 2 x 2 points per cell, uGIMP, h = B/4, 15
    steps): at finite strain with F-bar the peak pressure is the small-strain B-bar one over
    the same patch (measured over the stencil groups 5.6640 against 5.6570 c_u, +0.12 %;
    over the cells 5.8651 against 5.8565 c_u, +0.15 %); at finite strain without it the grid
    locks (7.8047 c_u, +38 %). The h = B/8 runs are in demos/fbar_locking.py."""
    from gimpx.problems import run_footing, strip_footing

    def peak(bbar: bool, finite: bool) -> float:
        problem = strip_footing(2, 2, steps=15)
        if bbar:
            problem.scene.effects.append(gimpx.BBar(patch=patch))
        if finite:
            problem.scene.effects.append(gimpx.FiniteStrain())
        rows = run_footing(problem)[1]
        assert rows["failure"] is None
        return rows["peak"]

    reference = peak(True, False)
    assert abs(peak(True, True) / reference - 1.0) < 0.002
    if patch == "group":
        assert peak(False, True) / reference > 1.3


def test_fbar_state_survives_a_checkpoint(tmp_path):
    """det(F_bar) (``fbar_J``) is point state: a run resumed from a checkpoint ends where the
    uninterrupted one does."""
    from gimpx.checkpoint import resume, write_checkpoint
    from gimpx.problems import strip_footing

    def scene():
        s = strip_footing(2, 2, steps=6).scene
        s.effects += [gimpx.FiniteStrain(), gimpx.BBar()]
        return s

    reference = scene().run()
    assert np.ptp(reference.points.state[FBAR_J]) > 1e-5
    prepared = scene().validate()
    solver = gimpx.Solver(prepared)
    for step, target in enumerate(prepared.loading.factors()[:3], start=1):
        solver.advance(target, step)
    write_checkpoint(tmp_path, solver)
    resumed = resume(scene(), tmp_path)
    resumed.run()
    np.testing.assert_allclose(resumed.points.state[FBAR_J], reference.points.state[FBAR_J],
                               rtol=1e-12)
    np.testing.assert_allclose(resumed.points.stress, reference.points.stress, rtol=0,
                               atol=1e-10 * np.abs(reference.points.stress).max())


def test_cell_fractions_of_the_domains_against_a_loop_over_every_cell(rng):
    """The fractions of each point's domain inside each grid cell (the weights of the cell
    average) against a plain loop over all cells and axes: domains of 0.1 to 2.4 cells, some
    on grid lines, clipped at the grid's edge, and zero-width points (MPM) in their cell."""
    from gimpx.kinematics.fbar import cell_overlaps

    grid = gimpx.BackgroundGrid.box([-1.0, 0.0], [2.0, 1.5], [6, 4])
    n = 40
    x = np.column_stack([rng.uniform(-1.0, 2.0, n), rng.uniform(0.0, 1.5, n)])
    hw = rng.uniform(0.05, 1.2, (n, 2)) * grid.spacing
    x[:5, 0] = -0.5 + hw[:5, 0]  # domains starting on a grid line
    hw[-3:] = 0.0
    cells, fractions = cell_overlaps(grid, x, hw)
    dense = np.zeros((n, int(np.prod(grid.cells))))
    np.add.at(dense, (np.repeat(np.arange(n), cells.shape[1]), cells.ravel()),
              fractions.ravel())
    expected = np.zeros_like(dense)
    for p in range(n):
        lo = np.maximum(x[p] - hw[p], grid.lower)
        hi = np.minimum(x[p] + hw[p], grid.upper)
        for j in range(grid.cells[1]):
            for i in range(grid.cells[0]):
                c0 = grid.lower + np.array([i, j]) * grid.spacing
                if hw[p].max() == 0.0:
                    inside = np.all((x[p] >= c0) & (x[p] < c0 + grid.spacing))
                    expected[p, i + j * grid.cells[0]] = float(inside)
                    continue
                part = np.clip(np.minimum(hi, c0 + grid.spacing) - np.maximum(lo, c0), 0, None)
                expected[p, i + j * grid.cells[0]] = np.prod(part / (hi - lo))
    np.testing.assert_allclose(dense, expected, atol=1e-14)
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=1e-14)
