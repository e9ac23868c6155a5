"""Conditions carried by particles (gimpx.terms.particles): a penalty displacement that
follows the points, its exact tangent, its reaction, its O(1/beta) error, a traction on
particles, TOML access and the input checks."""

import numpy as np
import pytest

import gimpx
from gimpx import (
    BackgroundGrid,
    Dirichlet,
    FiniteStrain,
    GimpxError,
    LinearElastic,
    Loading,
    MaterialPoints,
    ParticleDisplacement,
    ParticleTraction,
    Scene,
    Solver,
    VonMises,
)
from gimpx.analytical import hencky_plane_strain_compression
from gimpx.assembly import StencilAssembler
from gimpx.problems import following_platen_block, penetrating_footing, run_following_block
from gimpx.solver.newton import NewtonSystem, assemble_residual
from gimpx.terms import Iterate, StepData


def _elastic_block(penalty=1e3, cells=4, E=1e3, nu=0.3, delta=0.01, steps=1, **kwargs):
    """A unit elastic block on smooth supports, its top row of points pushed down by the
    penalty with the homogeneous field u_y = -delta Y."""
    h = 1.0 / cells
    grid = BackgroundGrid.box([0.0, 0.0], [2.0, 1.0], [2 * cells, cells])
    points = MaterialPoints.seed(grid, 2, 0.0, box=([0.0, 0.0], [1.0, 1.0]))
    platen = ParticleDisplacement([1], value=lambda X: -delta * X[:, 1],
                                  box=([0.0, 1.0 - h / 2], [1.0, 1.0]), penalty=penalty,
                                  name="platen", **kwargs)
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller", name="base"), platen]
    return Scene(grid=grid, points=points, material=LinearElastic(E, nu), effects=effects,
                 loading=Loading(steps=steps)), platen


@pytest.mark.parametrize("face", [None, "+y"])
def test_penalty_tangent_is_the_derivative_of_its_residual(face):
    """Central differences of the penalty's residual (its part constant in the step plus the
    constant blocks' K du) against K v, after a committed step (u^n != 0), at load factor
    0.7 of a finite-strain cpGIMP scene, at the points' centres and on their faces."""
    scene, platen = _elastic_block(face=face)
    scene.scheme = "cpgimp"
    scene.effects.append(FiniteStrain())
    solver = Solver(scene.validate())
    solver.advance(0.5, 1)
    grid, points = solver.grid, solver.points
    stencil = gimpx.build_stencil(grid, points, scene.scheme)
    data = StepData(2, grid, points, stencil, stencil.active_nodes(0.0), solver.material,
                    load_factor_start=0.5, load_factor=0.7)
    platen.begin_step(data)
    blocks = platen.constant_blocks(data)
    data.assembler = asm = StencilAssembler(grid, stencil, None, None, [blocks])
    system = NewtonSystem(data, np.zeros(0, np.int64), np.zeros(0), np.zeros((asm.n_nodes, 2)))

    def residual(du):
        r = assemble_residual([platen], data, Iterate(du), system, 0.0,
                              lambda v: asm.owned_norm(v, grid.comm))
        return r.u.ravel()

    ne = asm.local_dofs.shape[1]
    matrix = asm.assemble_matrix(np.zeros((asm.group_starts.size - 1, ne, ne)),
                                 np.zeros(asm.n_owned_nodes * 2))
    K = asm.local_dense(matrix)  # (rows in local dof order: the CSR matrix's follow the lattice)
    rng = np.random.default_rng(3)
    du = rng.uniform(-1e-3, 1e-3, (asm.n_nodes, 2))
    v = rng.uniform(-1.0, 1.0, (asm.n_nodes, 2))
    eps = 1e-6
    fd = (residual(du + eps * v) - residual(du - eps * v)) / (2 * eps)
    assert np.abs(K @ v.ravel()).max() > 0.0
    np.testing.assert_allclose(fd, K @ v.ravel(), rtol=0, atol=1e-9 * np.abs(K).max())
    # the x rows are free (a smooth platen): the penalty has no x stiffness
    assert np.abs(K[0::2, :]).max() == 0.0
    # the penalty's reaction is minus the sum of its nodal force (partition of unity)
    it = Iterate(du)
    assert platen.reaction(data, it) == pytest.approx(-residual(du).reshape(-1, 2).sum(0),
                                                      rel=1e-12, abs=1e-12)
    asm.destroy()


def test_penalty_reaction_is_reported_and_balances_the_base(tmp_path):
    """The penalty's own force is the reaction under its name in the record and in
    reactions.csv; it balances the base roller (no other vertical force acts), and on the
    points' top faces it matches the elastic plane-strain closed form E/(1 - nu^2) delta W
    up to the penalty's error (measured -5.5e-4 with beta = 1e3, h = 1/4)."""
    E, nu, delta = 1e3, 0.3, 0.01
    scene, platen = _elastic_block(E=E, nu=nu, delta=delta, face="+y")
    solver = scene.run(tmp_path / "run")
    reactions = solver.history[-1].reactions
    assert set(reactions) >= {"platen", "base"}
    assert reactions["platen"][1] == pytest.approx(-reactions["base"][1], rel=1e-9)
    assert reactions["platen"][0] == 0.0
    exact = -E / (1 - nu**2) * delta * 1.0
    assert reactions["platen"][1] == pytest.approx(exact, rel=7e-4)
    header, row = (tmp_path / "run" / "reactions.csv").read_text().splitlines()[:2]
    columns = dict(zip(header.split(","), row.split(","), strict=True))
    assert float(columns["platen_y"]) == pytest.approx(reactions["platen"][1], rel=1e-12)


def test_penalty_at_the_centres_costs_a_first_order_boundary_layer():
    """At the points' centres the penalty's force enters half a point spacing inside: the
    force is off the closed form by O(h) (measured +5.4 % and +2.5 % for h = 1/4, 1/8),
    which the faces remove."""
    exact = -1e3 / (1 - 0.3**2) * 0.01
    errors = []
    for cells in (4, 8):
        scene, _ = _elastic_block(cells=cells)
        errors.append(scene.run().history[-1].reactions["platen"][1] / exact - 1.0)
    assert 0.04 < errors[0] < 0.06
    assert np.log2(errors[0] / errors[1]) == pytest.approx(1.0, abs=0.15)


def test_penalty_error_falls_as_one_over_beta():
    """The gap |u_p - g_p| of the penalised points and the force error against the closed
    form are O(1/beta): observed order 1 between beta = 1e2, 1e3, 1e4 (measured 1.00)."""
    exact = -1e3 / (1 - 0.3**2) * 0.01
    gaps, errors = [], []
    for beta in (1e2, 1e3, 1e4):
        scene, platen = _elastic_block(penalty=beta, face="+y")
        force = scene.run().history[-1].reactions["platen"][1]
        gaps.append(platen.last_gap)
        errors.append(abs(force / exact - 1.0))
    assert -np.diff(np.log10(gaps)) == pytest.approx([1.0, 1.0], abs=0.02)
    assert -np.diff(np.log10(errors)) == pytest.approx([1.0, 1.0], abs=0.05)
    assert gaps[1] < 1e-3 * 0.01  # beta = 1e3: a thousandth of the prescribed motion


def test_block_pushed_past_a_cell_follows_the_platen_and_the_hencky_closed_form():
    """A hardening von Mises block at finite strain pushed 1.2 cells by a platen of
    particles (on their top faces) follows the Hencky closed form (measured within 1.49 %
    at every step, h = 0.25, cpGIMP), while the same motion on the grid plane loses the
    material and its force (measured -52 % at the end)."""
    exact = None
    for grid_platen in (False, True):
        problem = following_platen_block(cells=4, push_cells=1.2, steps=12,
                                         grid_platen=grid_platen)
        _, rows = run_following_block(problem)
        assert rows["failure"] is None
        stretch = np.array(rows["stretch"])
        if exact is None:
            exact = -hencky_plane_strain_compression(1e3, 0.3, 1.0, 100.0, stretch,
                                                     2000) / stretch
        error = np.array(rows["force"]) / exact - 1.0
        if grid_platen:
            assert error[-1] < -0.4
        else:
            assert np.abs(error).max() < 0.015


def test_a_body_held_only_by_the_penalty_is_not_a_rigid_body_mode():
    """The penalty holds the dofs its points reach (supported_dofs): a block with no
    Dirichlet condition, every point prescribed in both components, validates and moves by
    the prescribed rigid translation (up to round-off: no stress)."""
    grid = BackgroundGrid.box([0.0, 0.0], [2.0, 1.0], [4, 2])
    points = MaterialPoints.seed(grid, 2, 0.0, box=([0.0, 0.0], [1.0, 1.0]))
    term = ParticleDisplacement([0, 1], value=[0.3, -0.1], box=([0.0, 0.0], [1.0, 1.0]))
    scene = Scene(grid=grid, points=points, material=LinearElastic(1e3, 0.3), effects=[term])
    solver = scene.run()
    u = solver.points.displacement
    np.testing.assert_allclose(u, np.broadcast_to([0.3, -0.1], u.shape), rtol=0, atol=1e-12)
    assert np.abs(solver.points.stress).max() < 1e-9
    with pytest.raises(GimpxError, match="rigid-body mode"):
        Scene(grid=grid, points=points.copy(), material=LinearElastic(1e3, 0.3),
              effects=[ParticleDisplacement([1], -0.1, box=([0, 0], [1, 1]))]).validate()


def test_traction_on_particles_is_carried_to_the_base():
    """A nominal traction t on the top particles of an elastic block: the base takes -t W
    exactly (a dead load following the points); on the points' top faces the stress is t
    at every point (on their centres the loaded row carries half of it)."""
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [4, 4])
    points = MaterialPoints.seed(grid, 2, 0.0)
    t = -2.0
    load = ParticleTraction([0.0, t], axis=1, box=([0.0, 0.9], [1.0, 1.0]), face="+y")
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller", name="base"), load]
    scene = Scene(grid=grid, points=points, material=LinearElastic(1e6, 0.3),
                  effects=effects)
    solver = scene.run()
    assert solver.history[-1].reactions["base"][1] == pytest.approx(-t * 1.0, rel=1e-12)
    np.testing.assert_allclose(solver.points.stress[:, 1, 1], t, rtol=1e-6)


def test_particle_displacement_from_toml_runs(tmp_path):
    """TOML: ``type = "particle_displacement"`` with a box, components and a value."""
    path = tmp_path / "block.toml"
    path.write_text("""
[grid]
lower = [0.0, 0.0]
upper = [2.0, 1.0]
cells = [8, 4]
[material]
type = "linear_elastic"
E = 1000.0
nu = 0.3
[[body]]
points_per_cell = 2
density = 0.0
box = {lower = [0.0, 0.0], upper = [1.0, 1.0]}
[[effects]]
type = "dirichlet"
axis = 0
position = 0.0
kind = "roller"
[[effects]]
type = "dirichlet"
axis = 1
position = 0.0
kind = "roller"
[[effects]]
type = "particle_displacement"
components = [1]
value = -0.01
box = [[0.0, 0.9], [1.0, 1.0]]
face = "+y"
name = "platen"
[[effects]]
type = "particle_traction"
traction = [1.0, 0.0]
axis = 0
box = [[0.9, 0.0], [1.0, 1.0]]
face = "+x"
""")
    scene = Scene.from_toml(path)
    solver = scene.run()
    assert solver.history[-1].reactions["platen"][1] < 0.0
    top = solver.points.x0[:, 1] > 0.9
    disp = solver.points.displacement[top, 1]
    # the faces at Y = 1 move by -0.01: the homogeneous field u_y = -0.01 Y at the centres,
    # up to the penalty's gap (measured 5.5e-4)
    np.testing.assert_allclose(disp, -0.01 * solver.points.x0[top, 1], rtol=1e-3)
    assert solver.history[-1].reactions["roller_x=0"][0] == pytest.approx(-1.0, rel=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(components=[2], box=([0, 0.9], [1, 1])), "component 2 does not exist"),
    (dict(components=[1], box=([0, 5.0], [1, 6.0])), "no particle lies in the box"),
    (dict(components=[1]), "exactly one of 'box'"),
    (dict(components=[1], ids=[10**6]), "do not exist"),
    (dict(components=[1], box=([0, 0.9], [1, 1]), penalty=-1.0), "penalty must be > 0"),
    (dict(components=[1, 1], box=([0, 0.9], [1, 1])), "repeat"),
    (dict(components=[1], value=[1.0, 2.0], box=([0, 0.9], [1, 1])), "one per component"),
])
def test_particle_displacement_input_checks(kwargs, match):
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [2, 2])
    points = MaterialPoints.seed(grid, 2, 0.0)
    with pytest.raises(GimpxError, match=match):
        term = ParticleDisplacement(**kwargs)
        Scene(grid=grid, points=points, material=VonMises(1e3, 0.3, 1.0),
              effects=[Dirichlet(1, 0.0, "fixed"), term]).validate()


def test_particle_displacement_refuses_indirect_control():
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [2, 2])
    points = MaterialPoints.seed(grid, 2, 0.0)
    term = ParticleDisplacement([1], -0.01, box=([0, 0.9], [1, 1]))
    load = gimpx.PointLoad([0.0, -1.0], ids=[0])
    scene = Scene(grid=grid, points=points, material=VonMises(1e3, 0.3, 1.0),
                  effects=[Dirichlet(1, 0.0, "fixed"), term, load],
                  loading=Loading(steps=1, control=gimpx.IndirectControl([0], [1.0], 1, -0.1)))
    with pytest.raises(GimpxError, match="indirect control"):
        scene.validate()


def test_penetrating_footing_first_steps_near_prandtl():
    """The reduced footing: the rigid footing of particles (rough, u_x = 0 and u_y
    prescribed at the points' centres) on the weightless Tresca soil, two steps to 0.4 % of
    B: the steps converge and the bearing pressure lies above (2 + pi) c_u, within the
    coarse grid's error (h = B/4, 2 x 2 points, B-bar, cpGIMP: measured +17.1 %)."""
    problem = penetrating_footing(cells_per_half_width=4, penetration=0.004, steps=2)
    from gimpx.problems import PRANDTL, run_penetrating_footing

    _, rows = run_penetrating_footing(problem)
    assert rows["failure"] is None
    assert PRANDTL < rows["q"][-1] < 1.18 * PRANDTL


def test_a_face_platen_starts_each_step_from_the_gap_it_converged_to():
    """The softening block of demos/compression_band.py (8 cells, local model, finite strain,
    moving points, uGIMP) under a platen on the top particles' faces: the face displacement
    the penalty measures is the sum of the converged face increments (the point state
    FACE_DISPLACEMENT), so the converged state of a step is in balance on the next step's
    stencils up to what the moving stencils redistribute: after the elastic first step
    3.4e-4 of the force scale (recomputing the face from the moved centre and half-width,
    as before, left 35 times the force scale), after the next steps at most 0.55 (before:
    120 to 1160)."""
    from gimpx import problems
    from gimpx.solver import Solver
    from gimpx.terms.particles import FACE_DISPLACEMENT

    displacements = [0.002] + list(np.linspace(0.002, 0.12, 7)[1:4])
    problem = problems.shear_band_block(
        8, gradient=False, hardening=-20.0, displacements=displacements, empty_cells=6,
        residual_yield=0.3, move_points=True, finite_strain=True, following_platen=True)
    scene = problem.scene
    scene.solver.adaptive, scene.solver.max_cuts, scene.solver.line_search = True, 8, 8
    solver = Solver(scene)
    imbalance = []
    for k, factor in enumerate(scene.loading.factors(), start=1):
        solver.advance(factor, k)
        imbalance.append(solver.start_imbalance())
    solver.close()
    assert any(key.startswith(FACE_DISPLACEMENT) for key in solver.points.state)
    assert imbalance[0] < 5e-4, imbalance
    assert max(imbalance[1:]) < 0.6, imbalance
