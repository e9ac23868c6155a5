"""B-bar anti-locking (volumetric strain averaged over stencil groups)."""


import numpy as np
import pytest

import gimpx
from gimpx.problems import FOOTING, run_footing, strip_footing


@pytest.mark.parametrize("patch", ["group", "cell", "nodal"])
@pytest.mark.parametrize("dim", [2, 3])
def test_bbar_passes_the_patch_test(rng, dim, patch):
    """A uniform strain has a uniform volumetric part: B-bar reproduces it exactly over
    every patch."""
    from test_elastic_solver import tiled_points

    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, [3] * dim)
    points = tiled_points(rng, grid, 7 if dim == 2 else 5)  # a random tiling of the grid
    A = rng.uniform(-1e-3, 1e-3, (dim, dim))
    effects = [gimpx.Dirichlet(a, p, "displacement", components=range(dim),
                               value=lambda x: x @ A.T)
               for a in range(dim) for p in (0.0, 1.0)] + [gimpx.BBar(patch=patch)]
    scene = gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(1e3, 0.49),
                        effects=effects)
    solver = scene.run()
    exact = 0.5 * (A + A.T)
    assert np.abs(solver.points.strain[:, :dim, :dim] - exact).max() < 1e-10


def test_bbar_removes_locking_from_the_footing_limit_load():
    """Prandtl footing, h = B/8, von Mises (isochoric flow), against (2 + pi) c_u. Measured
    peak pressure error: 1 point per cell +3.7 %; 2 x 2 points per cell +33.9 % (locking) and
    +5.06 % with B-bar (asserted below +5.2 %)."""
    errors = {}
    for ppc, bbar in ((2, False), (2, True)):
        problem = strip_footing(4, ppc, steps=30)
        if bbar:
            problem.scene.effects.append(gimpx.BBar())
        errors[bbar] = run_footing(problem)[1]["error"]
    assert errors[False] > 0.25
    assert 0.0 < errors[True] < 0.052


def test_bbar_checks_its_context():
    """In 1D (uniaxial stress) there is no volumetric constraint to relax: refused. With
    finite strain the effect selects F-bar (tests/test_fbar.py)."""
    from gimpx.problems import hardening_bar

    scene = hardening_bar()
    scene.effects.append(gimpx.BBar())
    with pytest.raises(gimpx.GimpxError, match="bbar has no meaning in 1D"):
        scene.validate()


def test_bbar_unlocks_near_incompressible_elasticity():
    """A strip footing pressed into an elastic soil with nu = 0.4999: with 2 x 2 points per
    cell the soil locks (its stiffness is far above that of 1 point per cell); B-bar brings it
    back (measured stiffness ratios to 1 point per cell: 2x2 2.79, 2x2 with B-bar 1.0015,
    3x3 with B-bar 1.027; asserted within 0.16 % of 1 point per cell)."""
    def stiffness(ppc, bbar):
        scene = strip_footing(4, ppc, steps=1).scene
        scene.material = gimpx.LinearElastic(1e4, 0.4999)
        if bbar:
            scene.effects.append(gimpx.BBar())
        solver = scene.run()
        return -solver.history[-1].reactions[FOOTING][1]

    reference = stiffness(1, False)
    locked = stiffness(2, False) / reference
    unlocked = stiffness(2, True) / reference
    assert locked > 2.0
    assert abs(unlocked - 1.0) < 0.0016


@pytest.mark.parametrize("case, patch", [
    ("2d_von_mises_ugimp", "group"), ("2d_von_mises_ugimp", "cell"),
    ("2d_von_mises_cpgimp", "cell"), ("2d_elastic_mpm", "cell"),
    ("2d_von_mises_cpgimp", "nodal"), ("3d_elastic_cpgimp", "cell"),
    ("3d_elastic_ugimp", "nodal")])
def test_bbar_tangent_against_central_differences(rng, case, patch):
    """K v against central differences of the B-bar internal force (h = 1e-7) at a finite
    increment from a committed step whose points moved (domains across grid lines, so a
    point's cell fractions reach two cells): relative error below 1e-6, with plastic flow
    at every point for von Mises; over a projected patch the coupling beyond the stencil
    pairs matters (without it the error is of order one)."""
    from test_fbar import fbar_system

    from gimpx.terms import Tangent

    dim = 3 if case.startswith("3d") else 2
    material = (gimpx.VonMises(1e3, 0.45, 0.5) if "von_mises" in case
                else gimpx.LinearElastic(1e3, 0.49))
    scheme = case.rsplit("_", 1)[1]
    data, term, force = fbar_system(material, dim, scheme, {"patch": patch}, amplitude=0.05,
                                    finite=False)
    asm = data.assembler
    du = rng.uniform(-0.003, 0.003, (asm.n_nodes, dim))
    _, it = force(du)
    if "von_mises" in case:
        assert np.all(it.trial.state["eq_plastic_strain"]
                      > data.points.state["eq_plastic_strain"])
    k = Tangent()
    term.tangent(data, it, k)
    K = asm.assemble_matrix(k.displacement, np.zeros(asm.n_owned_nodes * dim), wide=k.wide)
    K = asm.local_dense(K)
    v = rng.uniform(-1.0, 1.0, (asm.n_nodes, dim))
    h = 1e-7
    fd = ((force(du + h * v)[0] - force(du - h * v)[0]) / (2 * h)).ravel()
    error = np.abs(K @ v.ravel() - fd).max() / np.abs(fd).max()
    assert error < 1e-6, error
    if k.wide is not None:
        K0 = asm.assemble_matrix(k.displacement, np.zeros(asm.n_owned_nodes * dim))
        K0 = asm.local_dense(K0)
        assert np.abs(K0 @ v.ravel() - fd).max() / np.abs(fd).max() > 1e-2
    asm.destroy()
