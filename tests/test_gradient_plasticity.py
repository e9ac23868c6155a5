"""Gradient plasticity in its micromorphic form (gimpx.gradient): the regularised return map
and its derivatives, the exact tangent of the coupled [u, kappa_bar] system at small and
finite strain, the 1D closed form (zone width, stress, plastic strain profile) and its
convergence, grid offsets, Kuhn-Tucker at every point, the local limits, moving points and
finite strain."""

import json

import numpy as np
import pytest

import gimpx
from gimpx import problems
from gimpx.basis.hermite import HermiteSpace
from gimpx.gradient import FIELD, GradientPlasticity
from gimpx.gradient.kernels import coupled_blocks, grouped_coupled, grouped_coupled_numpy
from gimpx.kinematics.hencky import hencky_update_numpy
from gimpx.materials.base import Nonlocal
from gimpx.solver.newton import NewtonSystem, assemble_residual, assemble_tangent
from gimpx.terms import Iterate, StepData


@pytest.fixture
def rng():
    return np.random.default_rng(11)


def softening_material():
    return gimpx.VonMises(E=1000.0, nu=0.3, sigma_y=1.0, hardening=-20.0, residual_yield=0.3)


def plastic_state(rng, material, n, dim):
    """Points with some plastic history and a strain that makes most of them flow."""
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 0.05, n)
    strain = np.zeros((n, 3, 3))
    a = rng.normal(size=(n, dim, dim)) * 3e-3
    strain[:, :dim, :dim] = a + a.transpose(0, 2, 1)
    kbar = state["eq_plastic_strain"] + rng.normal(size=n) * 1e-3
    return state, strain, Nonlocal(kbar, 200.0)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_regularised_return_derivatives_against_finite_differences(rng, dim):
    """d kappa / d eps, d kappa / d kappa_bar, d sigma / d kappa_bar and the tangent at fixed
    kappa_bar of the regularised von Mises return equal central differences (measured
    relative errors below 1e-9)."""
    material = softening_material()
    state, strain, reg = plastic_state(rng, material, 8, dim)
    r = material.update(strain, state, dim, regularisation=reg)
    c = r.coupling
    assert np.count_nonzero(c.dkappa_dkbar) >= 6  # most points flow
    h = 1e-7

    def at(strain_, kbar):
        return material.update(strain_, state, dim, regularisation=Nonlocal(kbar, 200.0))

    up, down = at(strain, reg.kappa_bar + h), at(strain, reg.kappa_bar - h)
    scale_s = np.abs(c.dstress_dkbar).max()
    assert np.allclose((up.coupling.kappa - down.coupling.kappa) / (2 * h), c.dkappa_dkbar,
                       atol=1e-8)
    assert np.allclose((up.stress - down.stress)[:, :dim, :dim] / (2 * h), c.dstress_dkbar,
                       atol=1e-8 * scale_s)
    for i in range(dim):
        for j in range(dim):
            e = np.zeros((3, 3))
            e[i, j] += 0.5 * h
            e[j, i] += 0.5 * h
            up, down = at(strain + e, reg.kappa_bar), at(strain - e, reg.kappa_bar)
            sym = (e[:dim, :dim] + e[:dim, :dim].T) / (2 * h)
            assert np.allclose((up.coupling.kappa - down.coupling.kappa) / (2 * h),
                               np.einsum("pkl,kl->p", c.dkappa_dstrain, sym), atol=1e-8)
            assert np.allclose((up.stress - down.stress)[:, :dim, :dim] / (2 * h),
                               np.einsum("pijkl,kl->pij", r.tangent, sym), atol=1e-6)


def test_regularised_return_is_the_local_one_with_a_shifted_yield_stress(rng):
    """From a virgin state with kappa_bar = 0 the return is the local one with the slope
    H + H_chi; far below (kappa_bar << kappa_n) the point stays elastic; points that do not
    flow keep their kappa exactly and have zero derivatives."""
    material = softening_material()
    state, strain, _ = plastic_state(rng, material, 6, 2)
    virgin = material.initial_state(6)
    hardened = gimpx.VonMises(E=1000.0, nu=0.3, sigma_y=1.0, hardening=-20.0 + 200.0)
    same = material.update(strain, virgin, 2, Nonlocal(np.zeros(6), 200.0))
    reference = hardened.update(strain, virgin, 2)
    assert np.count_nonzero(same.coupling.dkappa_dkbar) >= 4
    assert np.allclose(same.stress, reference.stress, atol=1e-12)
    low = material.update(strain, state, 2, Nonlocal(state["eq_plastic_strain"] - 1.0, 200.0))
    assert np.array_equal(low.coupling.kappa, state["eq_plastic_strain"])
    assert not np.any(low.coupling.dkappa_dstrain) and not np.any(low.coupling.dkappa_dkbar)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_floored_return_flows_at_the_residual_strength(rng, dim):
    """Where the micro-force H_chi (kappa_bar - kappa) exceeds sigma_y(kappa) minus the
    residual strength the regularised yield stress is floored: the point flows with f = 0 at
    the residual yield stress (not below it), its kappa and stress do not depend on
    kappa_bar (zero derivatives, equal to central differences) and its tangent at fixed
    kappa_bar is the perfectly plastic one (central differences); the other points keep the
    unfloored return."""
    material = softening_material()
    n = 8
    state, strain, _ = plastic_state(rng, material, n, dim)
    strain *= 3.0  # every point flows
    over = np.arange(n) % 2 == 0
    # kappa_bar 0.05 above kappa: 200 x 0.05 = 10 > sigma_y - residual on half the points
    kbar = state["eq_plastic_strain"] + np.where(over, 5e-2, 0.0)
    r = material.update(strain, state, dim, regularisation=Nonlocal(kbar, 200.0))
    flowed = r.coupling.kappa > state["eq_plastic_strain"]
    assert flowed.all()
    floored = material.floored_by_regularisation(r.state, kbar, 200.0)
    assert np.array_equal(floored, over)
    f = material.regularised_yield_function(r.stress, r.state, kbar, 200.0, dim)
    assert np.abs(f).max() < 1e-12
    q = material.equivalent_stress(r.stress, dim)
    assert np.allclose(q[over], material.residual_yield, rtol=1e-12)
    assert not np.any(r.coupling.dkappa_dkbar[over])
    assert not np.any(r.coupling.dstress_dkbar[over])
    h = 1e-7

    def at(strain_, kb):
        return material.update(strain_, state, dim, regularisation=Nonlocal(kb, 200.0))

    up, down = at(strain, kbar + h), at(strain, kbar - h)
    assert np.allclose((up.coupling.kappa - down.coupling.kappa) / (2 * h),
                       r.coupling.dkappa_dkbar, atol=1e-8)
    for i in range(dim):
        for j in range(dim):
            e = np.zeros((3, 3))
            e[i, j] += 0.5 * h
            e[j, i] += 0.5 * h
            up, down = at(strain + e, kbar), at(strain - e, kbar)
            sym = (e[:dim, :dim] + e[:dim, :dim].T) / (2 * h)
            assert np.allclose((up.coupling.kappa - down.coupling.kappa) / (2 * h),
                               np.einsum("pkl,kl->p", r.coupling.dkappa_dstrain, sym),
                               atol=1e-8)
            assert np.allclose((up.stress - down.stress)[:, :dim, :dim] / (2 * h),
                               np.einsum("pijkl,kl->pij", r.tangent, sym), atol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_regularised_hencky_coupling_against_finite_differences(rng, dim):
    """At finite strain the coupling is in the current configuration: d kappa / d h with
    h = d(dF) dF^-1 and d sigma / d kappa_bar of the Cauchy stress equal central differences
    of hencky_update_numpy (measured 4e-10 and 3e-9 relative)."""
    material = softening_material()
    n = 5
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0, 0.05, n)
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    F_n[:, :dim, :dim] += rng.normal(size=(n, dim, dim)) * 0.05
    be_n = F_n @ F_n.transpose(0, 2, 1)
    grad = rng.normal(size=(n, dim, dim)) * 4e-3
    G_n = rng.normal(size=(n, 4, dim))
    kbar = state["eq_plastic_strain"] + rng.normal(size=n) * 1e-3

    def run(g, kb):
        return hencky_update_numpy(material, g, G_n, F_n, be_n, np.ones(n), state, dim,
                                   Nonlocal(kb, 200.0))

    r = run(grad, kbar)
    assert np.count_nonzero(r.coupling.dkappa_dkbar) >= 4
    dF = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    dF[:, :dim, :dim] += grad
    inverse = np.linalg.inv(dF)[:, :dim, :dim]
    h = 1e-7
    for k in range(dim):
        for m in range(dim):
            e = np.zeros((dim, dim))
            e[k, m] = h
            fd = (run(grad + e, kbar).coupling.kappa - run(grad - e, kbar).coupling.kappa) / (
                2 * h)
            exact = np.einsum("pl,pl->p", r.coupling.dkappa_dstrain[:, k, :], inverse[:, m, :])
            assert np.allclose(fd, exact, atol=1e-8)
    fd = (run(grad, kbar + h).stress - run(grad, kbar - h).stress)[:, :dim, :dim] / (2 * h)
    assert np.allclose(fd, r.coupling.dstress_dkbar,
                       atol=1e-7 * np.abs(r.coupling.dstress_dkbar).max())


def random_blocks_input(rng, n, nn, d, nh, geometric):
    args = {"gradients": rng.normal(size=(n, nn, d)), "volume": rng.uniform(0.5, 1.5, n),
            "h": rng.normal(size=(n, nh)), "grad_h": rng.normal(size=(n, nh, d)),
            "stress_kbar": rng.normal(size=(n, d, d)), "kappa_strain": rng.normal(size=(n, d, d)),
            "kbar_kbar": rng.normal(size=n), "c": 0.7, "grad_kbar": None, "local": None}
    if geometric:
        args["grad_kbar"] = rng.normal(size=(n, d))
        args["local"] = rng.normal(size=n)
    return args


@pytest.mark.parametrize("geometric", [False, True])
def test_grouped_coupled_blocks_are_the_sums_of_the_particle_blocks(rng, geometric):
    """The compiled group sums of K_ul, K_lu, K_ll equal the numpy reference and the sums of
    coupled_blocks over the points of each group, to round-off."""
    args = random_blocks_input(rng, 40, 9, 2, 16, geometric)
    args["stress_kbar"][::3] = 0.0  # points that do not flow: no K_ul (skipped)
    order = rng.permutation(40)[:30].astype(np.int64)
    starts = np.r_[0, np.cumsum(rng.multinomial(30, np.ones(8) / 8))].astype(np.int64)
    fast = grouped_coupled(**args, order=order, starts=starts, compiled=True)
    reference = grouped_coupled_numpy(**args, order=order, starts=starts)
    per_point = coupled_blocks(**args)
    for g in range(starts.size - 1):
        members = order[starts[g]:starts[g + 1]]
        for k in range(3):
            assert np.allclose(fast[k][g], per_point[k][members].sum(axis=0), atol=1e-12)
            if members.size:
                assert np.allclose(reference[k][g], fast[k][g], atol=1e-12)


def step_at(solver, step_index):
    """A load step's data, assembler and Newton system at the solver's current state."""
    grid, points = solver.grid, solver.points
    stencil = gimpx.build_stencil(grid, points, solver.scene.scheme)
    data = StepData(step_index, grid, points, stencil,
                    stencil.active_nodes(solver.scene.active_tolerance), solver.material,
                    rtol=1e-9)
    for term in solver.terms:
        term.begin_step(data)
    data.assembler = asm = solver._assembler(data)
    system = NewtonSystem(data, np.zeros(0, np.int64), np.zeros(0),
                          np.zeros((asm.n_nodes, grid.dim)))
    return data, asm, system


def coupled_tangent_mismatch(solver, rng) -> tuple[float, float, int]:
    """The assembled matrix K of the coupled [u, kappa_bar] system against central
    differences of the assembled residual, at a random iterate of the next step of
    ``solver`` (its displacement and field increments of size 2e-4), along a random
    displacement direction and a random direction of the free field dofs.

    Returns:
        The largest abs(K v - FD) over the active displacement rows and over the free field
        rows, each divided by the largest abs(K); the points that flow in the iterate.
    """
    data, asm, system = step_at(solver, 4)
    terms = solver.terms

    def residual(du, field):
        it = Iterate(du.copy(), {FIELD: field.copy()})
        for term in terms:
            term.evaluate(data, it)
        r = assemble_residual(terms, data, it, system, 0.0,
                              lambda v: asm.owned_norm(v, solver.grid.comm))
        return r.u.ravel().copy(), r.fields[FIELD].copy(), r.free[FIELD].copy(), it

    du = rng.uniform(-1, 1, (asm.n_nodes, 2)) * 2e-4
    field = rng.uniform(-1, 1, asm.n_l) * 2e-4
    free = residual(du, field)[2]
    field[~free] = 0.0
    *_, it = residual(du, field)
    plastic = int(np.sum(it.trial.state["eq_plastic_strain"]
                         > solver.points.state["eq_plastic_strain"]))
    matrix = assemble_tangent(terms, data, it, system, [FIELD])
    K = matrix.convert("dense").getDenseArray().copy()  # a view of the matrix's memory
    matrix.destroy()
    gu, gl = asm.global_dofs[: asm.n_nodes * 2], asm.l_global[: asm.n_l]
    active = np.repeat(data.active, 2)
    scale, eps = np.abs(K).max(), 1e-7
    error_u = error_l = 0.0
    for vu, vl in ((rng.uniform(-1, 1, du.shape), 0 * field),
                   (0 * du, np.where(free, rng.uniform(-1, 1, field.shape), 0.0))):
        up, down = residual(du + eps * vu, field + eps * vl), residual(du - eps * vu,
                                                                       field - eps * vl)
        x = np.zeros(K.shape[0])
        x[gu], x[gl] = vu.ravel(), vl
        Kx = K @ x
        fd_u, fd_l = (up[0] - down[0]) / (2 * eps), (up[1] - down[1]) / (2 * eps)
        error_u = max(error_u, np.abs(Kx[gu][active] - fd_u[active]).max() / scale)
        error_l = max(error_l, np.abs(Kx[gl][free] - fd_l[free]).max() / scale)
    return float(error_u), float(error_l), plastic


@pytest.mark.parametrize("finite, scheme", [(False, "ugimp"), (True, "ugimp"),
                                            (True, "cpgimp")])
def test_coupled_tangent_against_finite_differences(rng, finite, scheme):
    """The assembled matrix of the coupled [u, kappa_bar] system (material tangent, coupled
    blocks, at finite strain the geometric terms of the micro-force balance in the current
    configuration) equals central differences of the assembled residual, at a plastic state
    with moving points inside a larger grid (measured 1e-8 of the largest entry)."""
    problem = problems.shear_band_block(
        3, gradient=True, width=0.6, hardening=-20.0, displacements=[2.0e-3, 2.6e-3, 3.2e-3],
        empty_cells=1, residual_yield=0.3, move_points=True, finite_strain=finite,
        imperfection=0.4)
    problem.scene.scheme = scheme
    solver = gimpx.Solver(problem.scene.validate())
    for k, factor in enumerate(problem.scene.loading.factors(), 1):
        solver.advance(factor, k)
    assert (solver.points.state["eq_plastic_strain"] > 0).sum() > 100
    error_u, error_l, _ = coupled_tangent_mismatch(solver, rng)
    assert error_u < 1e-7 and error_l < 1e-7, (error_u, error_l)


@pytest.mark.parametrize("patch, scheme", [("group", "ugimp"), ("cell", "cpgimp"),
                                           ("nodal", "ugimp")])
def test_coupled_tangent_with_fbar_against_finite_differences(rng, patch, scheme):
    """With F-bar (finite strain, von Mises) the assembled matrix of the coupled
    [u, kappa_bar] system, its F-bar coupling included (over the groups, or beyond the stencil
    pairs over cells and nodes), equals central differences of the assembled residual at a
    plastic state with moving points inside a larger grid."""
    problem = problems.shear_band_block(
        3, gradient=True, width=0.6, hardening=-20.0, displacements=[2.0e-3, 2.6e-3, 3.2e-3],
        empty_cells=1, residual_yield=0.3, move_points=True, finite_strain=True,
        imperfection=0.4)
    problem.scene.scheme = scheme
    problem.scene.effects.append(gimpx.BBar(patch=patch))
    solver = gimpx.Solver(problem.scene.validate())
    assert solver.scene.internal.operator.name == "fbar"
    for k, factor in enumerate(problem.scene.loading.factors(), 1):
        solver.advance(factor, k)
    assert (solver.points.state["eq_plastic_strain"] > 0).sum() > 100
    error_u, error_l, _ = coupled_tangent_mismatch(solver, rng)
    assert error_u < 1e-7 and error_l < 1e-7, (error_u, error_l)


def softening_frictional(kind: str):
    """A softening Drucker-Prager or Mohr-Coulomb material (phi = 30, psi = 10 degrees)."""
    cls = {"drucker_prager": gimpx.DruckerPrager, "mohr_coulomb": gimpx.MohrCoulomb}[kind]
    extra = {"match": "plane_strain"} if kind == "drucker_prager" else {}
    return cls(1e3, 0.3, cohesion=1.0, friction_angle=30.0, dilation_angle=10.0,
               hardening=-20.0, residual_cohesion=0.3, **extra)


@pytest.mark.parametrize("kind", ["von_mises", "drucker_prager", "mohr_coulomb"])
def test_coupled_tangent_with_bbar_against_finite_differences(rng, kind):
    """With B-bar at small strain (over the stencil groups) the assembled matrix of the
    coupled [u, kappa_bar] system equals central differences of the assembled residual at a
    plastic state. For a pressure-dependent material d sigma / d kappa_bar and d kappa / d eps
    have a trace, and B-bar's volumetric part enters the coupled blocks (measured 1.2e-8,
    2.1e-9, 1.0e-9 for von Mises, Drucker-Prager, Mohr-Coulomb; without that part Newton
    does not converge on the Drucker-Prager block)."""
    material = None if kind == "von_mises" else softening_frictional(kind)
    displacements = ([2.0e-3, 2.6e-3, 3.2e-3] if material is None
                     else [4.0e-3, 5.0e-3, 6.0e-3])
    problem = problems.shear_band_block(3, gradient=True, width=0.6, hardening=-20.0,
                                        displacements=displacements, residual_yield=0.3,
                                        imperfection=0.4, material=material)
    problem.scene.effects.append(gimpx.BBar())
    solver = gimpx.Solver(problem.scene.validate())
    assert solver.scene.internal.operator.name == "bbar"
    for k, factor in enumerate(problem.scene.loading.factors(), 1):
        solver.advance(factor, k)
    error_u, error_l, plastic = coupled_tangent_mismatch(solver, rng)
    assert plastic > 50
    assert error_u < 1e-7 and error_l < 1e-7, (error_u, error_l)


def test_bbar_with_gradient_plasticity_refusals():
    """B-bar takes the gradient model at small strain over the stencil groups only (a
    projected patch's volumetric coupling reaches beyond the stencil pairs), and F-bar takes
    it for von Mises only (a hardening variable independent of the volume change): the rest is
    refused before the run, naming the fix."""
    problem = problems.shear_band_block(3, gradient=True, width=0.6, hardening=-20.0,
                                        displacements=[2.0e-3], residual_yield=0.3)
    problem.scene.effects.append(gimpx.BBar())
    problem.scene.validate()
    problem.scene.effects[-1] = gimpx.BBar(patch="cell")
    with pytest.raises(gimpx.GimpxError, match="patch = 'cell' is not combined with "
                       "gradient_plasticity at small strain"):
        problem.scene.validate()
    problem.scene.effects.append(gimpx.FiniteStrain())
    problem.scene.move_points = True
    problem.scene.validate()
    problem.scene.material = gimpx.DruckerPrager(1e3, 0.3, cohesion=1.0, friction_angle=20.0,
                                                 dilation_angle=5.0, hardening=-20.0)
    with pytest.raises(gimpx.GimpxError, match="F-bar with gradient_plasticity takes one von "
                       "Mises material"):
        problem.scene.validate()


# -- the 1D bar against its closed form -------------------------------------------------------
def run_bar(cells, **kwargs):
    problem = problems.softening_bar_problem(cells, gradient=True, **kwargs)
    scene, b = problem.scene, problem.parameters
    solver = scene.run()
    u = scene.loading.factors() * b["end_displacement"]
    sigma = np.array([-r.reactions["end"][0] for r in solver.history])
    exact = problems.softening_bar_stress(u, b["length"], b["E"], b["sigma_y_weak"], b["H"],
                                          b["w"])
    return scene, b, solver, sigma, exact


def test_closed_form_zone_tends_to_de_borst_muehlhaus():
    """The zone width 2a and the effective width W of the micromorphic model tend to
    de Borst & Muehlhaus' 2 pi sqrt(-c/H) as H_chi / |H| grows, as 1/sqrt(H_chi) (theta = pi -
    arctan sqrt(-H / (H + H_chi))): a factor of at least 3 per decade (sqrt(10) = 3.16)."""
    term = GradientPlasticity(c=2.0)
    dbm = 2 * np.pi * np.sqrt(2.0 / 50.0)
    gaps = []
    for factor in (10.0, 100.0, 1000.0):
        term.modulus_given = factor * 50.0
        gaps.append(abs(term.band_width(-50.0) - dbm))
        assert abs(term.effective_width(-50.0) - dbm) < 2.0 / np.sqrt(factor) * dbm
    assert gaps[0] > 3 * gaps[1] > 9 * gaps[2]
    made = GradientPlasticity.from_band_width(0.8, -50.0)
    made.modulus_given = None
    assert made.band_width(-50.0) == pytest.approx(0.8, rel=1e-12)


def test_softening_bar_matches_the_closed_form_and_converges():
    """End force against the exact softening branch (zone = weak zone, w = 1 = 2a): the
    largest error over the load history falls at order >= 1.7 (measured 0.043, 0.0123,
    0.0020 at 80, 160, 320 cells: orders 1.8 and 2.6), below 2.5e-3 sigma_y at 320 cells;
    the plastic strain profile within 3 % of its peak (measured 2.7 %)."""
    errors = []
    for cells in (80, 160, 320):
        scene, b, solver, sigma, exact = run_bar(cells)
        errors.append(np.abs(sigma - exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders >= 1.7), orders
    assert errors[-1] < 2.5e-3
    term = next(e for e in scene.effects if isinstance(e, GradientPlasticity))
    k, theta = term.zone(term.c, b["H"], term.modulus)
    x = solver.points.x[:, 0]
    profile = problems.softening_bar_kappa(x, sigma[-1], b["centre"], b["sigma_y_weak"],
                                           b["H"], k, theta)
    kappa = solver.points.state["eq_plastic_strain"]
    assert np.abs(kappa - profile).max() < 0.03 * profile.max()
    assert np.array_equal(kappa > 0, profile > 0)  # the zone, point by point


def test_zone_and_force_do_not_depend_on_where_the_grid_lies(rng):
    """Weak zones at random offsets from the grid (not a multiple of h): the plastic points
    are exactly the weak ones and the force history is that of the centred zone to 3e-4
    sigma_y (measured up to 1.7e-4, against a discretisation error of 1.2e-2 at this h)."""
    _, _, _, reference, _ = run_bar(160)
    for offset in rng.uniform(0.0, 10.0 / 160, 3):
        scene, b, solver, sigma, _ = run_bar(160, offset=float(offset))
        assert np.abs(sigma - reference).max() < 3e-4
        weak = np.abs(solver.points.x0[:, 0] - b["centre"]) < 0.5  # weak_width = 1
        assert np.array_equal(solver.points.state["eq_plastic_strain"] > 0, weak)


@pytest.mark.parametrize("residual", [0.3, 0.0])
def test_kuhn_tucker_holds_at_every_point_and_is_reported(tmp_path, residual):
    """At every converged step: f <= 1e-9 sigma_y where the point did not flow, a
    non-negative increment everywhere, f = 0 to 1e-9 where it flowed, the micro-force balance
    below rtol; summary.json carries the report of every step. The bar softens to a residual
    yield stress of 0.3 sigma_y, or to zero, and on to 4 times the peak's shortening. Softened
    to zero, the flanks of the zone reach the floor of the regularised yield stress (floored
    points in the report; measured up to 16), where without the floor f = 0 had no solution
    (abs(f) up to 0.11 sigma_y on this grid)."""
    problem = problems.softening_bar_problem(160, gradient=True, steps=24,
                                             end_displacement=0.04)
    problem.scene.material.residual_yield = residual
    problem.scene.run(tmp_path, overwrite=True)
    summary = json.loads((tmp_path / "summary.json").read_text())
    reports = [s["terms"]["gradient_plasticity"] for s in summary["steps"]]
    assert len(reports) == 24 and sum(r["plastic_points"] > 0 for r in reports) >= 18
    for r in reports:
        assert r["max_yield_elastic"] <= 1e-9
        assert r["min_increment"] >= 0.0
        assert r["max_consistency"] <= 1e-9
        assert r["balance"] <= 1e-9
    if residual == 0.0:
        assert max(r["floored_points"] for r in reports) > 0


def test_a_failed_step_says_what_the_gradient_model_saw():
    """A plastic step whose Newton runs out of iterations (2, no cuts) names the micro-force
    balance at the last iteration and the points that flowed, with the advice."""
    problem = problems.shear_band_block(4, gradient=True, width=0.6, hardening=-20.0,
                                        displacements=[2.0e-3, 4.0e-3], empty_cells=1,
                                        residual_yield=0.3)
    scene = problem.scene
    scene.solver.max_iterations = 2
    scene.solver.max_cuts = 0
    solver = gimpx.Solver(scene.validate())
    with pytest.raises(gimpx.ConvergenceError) as caught:
        for k, factor in enumerate(scene.loading.factors(), 1):
            solver.advance(factor, k)
    message = str(caught.value)
    assert "micro-force balance had a relative residual of" in message
    assert "flowed" in message and "max_cuts" in message
    solver.close()


def test_kuhn_tucker_in_a_2d_band_with_moving_points():
    """The block in plane-strain compression past the peak, points moving, finite strain,
    empty cells beside it: Kuhn-Tucker at every point of every step and few Newton
    iterations (median <= 6 past the peak; measured 4)."""
    displacements = [2.0e-3] + list(2.0e-3 + 1e-3 * np.arange(1, 9))
    problem = problems.shear_band_block(5, gradient=True, width=0.6, hardening=-20.0,
                                        displacements=displacements, empty_cells=2,
                                        residual_yield=0.3, move_points=True,
                                        finite_strain=True)
    solver = problem.scene.run()
    history = solver.history
    force = [-r.reactions["platen"][1] for r in history]
    assert force[-1] < 0.95 * max(force)  # softening
    for r in history:
        kt = r.terms["gradient_plasticity"]
        assert kt["max_yield_elastic"] <= 1e-9 and kt["min_increment"] >= 0.0
        assert kt["max_consistency"] <= 1e-9
    assert np.median([r.iterations for r in history[2:]]) <= 6


def test_homogeneous_response_equals_the_local_model_for_any_c():
    """No gradient of kappa (no weak zone, hardening): the gradient model is the local model,
    whatever c."""
    def bar(c=None):
        problem = problems.softening_bar_problem(40, hardening=100.0, sigma_y_weak=1.0,
                                                 end_displacement=0.03, steps=10)
        if c is not None:
            problem.scene.effects.append(GradientPlasticity(c))
        solver = problem.scene.run()
        return np.array([r.reactions["end"][0] for r in solver.history]), solver

    local_force, local = bar()
    for c in (0.1, 10.0):
        force, solver = bar(c)
        assert np.allclose(force, local_force, rtol=1e-9)
        assert np.allclose(solver.points.state["eq_plastic_strain"],
                           local.points.state["eq_plastic_strain"], rtol=1e-8)


def test_moving_points_equal_fixed_points_in_the_bar():
    """Updated Lagrangian (moving points, the grid reset every step) against fixed points:
    the same force history within 0.5 % of sigma_y (measured 2.4e-3 at 160 cells, 3.5e-3 at
    320, where the distance of either from the closed form is 1.0-1.2e-2 and 2.0-4.8e-3)."""
    _, _, _, fixed, _ = run_bar(160)
    _, _, _, moving, _ = run_bar(160, move_points=True)
    assert np.abs(moving - fixed).max() < 0.005


def test_gradient_effect_checks_its_input():
    with pytest.raises(gimpx.GimpxError, match="c must be finite and > 0"):
        problem = problems.softening_bar_problem(20, gradient=True)
        problem.scene.effects[-1].c = 0.0
        problem.scene.validate()
    problem = problems.softening_bar_problem(20, gradient=True)
    problem.scene.effects[-1].modulus_given = 10.0
    with pytest.raises(gimpx.GimpxError, match="must exceed the softening modulus"):
        problem.scene.validate()
    problem = problems.softening_bar_problem(20, gradient=True)
    problem.scene.material = gimpx.LinearElastic(1000.0, 0.0)
    with pytest.raises(gimpx.GimpxError, match="hardening_variable"):
        problem.scene.validate()
    problem = problems.softening_bar_problem(40, points_per_cell=2, gradient=True)
    with pytest.raises(gimpx.GimpxError, match="at least 3 points per cell per direction"):
        problem.scene.validate()
    problems.softening_bar_problem(40, points_per_cell=3, gradient=True).scene.validate()


def test_hermite_values_cover_the_points():
    """Every point lies in a Hermite cell of the grid (the field is evaluated everywhere)."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.5], [4, 6])
    points = gimpx.MaterialPoints.seed(grid, 3, 0.0)
    hv = HermiteSpace(grid).evaluate(points.x)
    assert np.all(hv.dofs >= 0)


def test_finite_strain_equals_small_strain_at_small_loads():
    """The block with the yield stress and the displacements scaled by 1e-4 (strains of 2e-7
    to 4e-7, the band forming): finite strain gives the small-strain platen force, plastic
    strains and stresses to 1e-6 (measured 1.4e-7, 6.5e-8 and 1.2e-7 relative)."""
    def run(finite):
        displacements = np.array([2.0e-3, 2.5e-3, 3e-3, 3.5e-3, 4e-3]) * 1e-4
        problem = problems.shear_band_block(
            4, gradient=True, width=0.6, hardening=-20.0, displacements=displacements,
            empty_cells=1, move_points=True, finite_strain=finite, imperfection=0.3)
        scene = problem.scene
        scene.material = gimpx.VonMises(E=1000.0, nu=0.3, sigma_y=1e-4, hardening=-20.0,
                                        residual_yield=3e-5)
        scene.points.state["sigma_y0"] *= 1e-4
        solver = scene.run()
        return (np.array([-r.reactions["platen"][1] for r in solver.history]),
                solver.points.state["eq_plastic_strain"], solver.points.stress)

    force_s, kappa_s, stress_s = run(False)
    force_f, kappa_f, stress_f = run(True)
    assert (kappa_s > 0).sum() > 100
    assert np.abs(force_f - force_s).max() < 1e-6 * np.abs(force_s).max()
    assert np.abs(kappa_f - kappa_s).max() < 1e-6 * kappa_s.max()
    assert np.abs(stress_f - stress_s).max() < 1e-6 * np.abs(stress_s).max()


def test_a_softened_body_rotated_rigidly_keeps_its_plastic_strain():
    """A stress-free body carrying a plastic strain field (kappa up to 0.01) inside a larger
    grid, rotated rigidly by 90 degrees in 9 steps at finite strain (prescribed on the plane
    through its centre): every point keeps its kappa exactly, stays stress free (below 1e-8
    E) and lies where the rotation puts it (1e-10); the nonlocal kappa_bar at the points,
    solved again on the grid at every step, stays within 2 % (RMS) of its value before
    the rotation (measured 1.1 %: the field's discretisation around the rotated body)."""
    centre = np.array([0.5, 1.0])

    def rotation(x, lam_n, lam):
        t = 0.5 * np.pi * (lam - lam_n)
        r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        return (x - centre) @ r.T + centre - x

    grid = gimpx.BackgroundGrid.box([-1.0, -0.5], [2.0, 2.5], [24, 24])
    points = gimpx.MaterialPoints.seed(grid, 3, 1.0, box=([0.0, 0.0], [1.0, 2.0]))
    material = softening_material()
    points.state = material.initial_state(points.count)
    s = points.x[:, 0] + 0.5 * points.x[:, 1] - 1.0
    points.state["eq_plastic_strain"][:] = 0.01 * np.exp(-(s / 0.5) ** 2)
    effects = [gimpx.Dirichlet(1, 1.0, "displacement", components=[0, 1], increment=rotation,
                               within=([-0.6, 0.9], [1.6, 1.1])),
               GradientPlasticity.from_band_width(0.6, -20.0), gimpx.FiniteStrain()]
    factors = [0.0] + list(np.linspace(0.0, 1.0, 10)[1:])
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                        loading=gimpx.Loading(factors_=factors))
    solver = gimpx.Solver(scene.validate())
    solver.advance(0.0, 1)  # kappa_bar for the given kappa, before any motion
    p = solver.points
    kappa0, kbar0, x0 = (p.state["eq_plastic_strain"].copy(), p.state["kappa_nonlocal"].copy(),
                         p.x.copy())
    for k, factor in enumerate(factors[1:], 2):
        solver.advance(factor, k)
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    assert np.array_equal(p.state["eq_plastic_strain"], kappa0)
    assert np.abs(p.stress).max() < 1e-8 * material.E
    np.testing.assert_allclose(p.x, (x0 - centre) @ R.T + centre, atol=1e-10)
    kbar = p.state["kappa_nonlocal"]
    assert np.linalg.norm(kbar - kbar0) < 0.02 * np.linalg.norm(kbar0)


def test_a_bar_translated_by_two_and_a_half_cells_then_softened_keeps_its_curve():
    """Moving points inside a larger grid, the bar held at its end particles
    (gimpx.ParticleDisplacement): softened past the peak, then translated rigidly by 2.5
    cells (the points cross cells carrying kappa and kappa_bar, the grid reset every step),
    then softened on; the force history of the last phase equals that of the same bar
    softened without the translation within 1 % (measured 0.9 % at 320 cells, 1.2 % at 160,
    3.5 % at 80: the points' stresses, not uniform in a cell of the zone, are out of balance
    on the grid of the new positions), and so does kappa (within 5 % of its peak, measured
    3.8 %)."""
    H, L, cells = -50.0, 10.0, 320
    h = L / cells
    grid = gimpx.BackgroundGrid.box([-1.0], [14.0], [int(round(15.0 / h))])

    def fresh():
        points = gimpx.MaterialPoints.seed(grid, 4, 0.0, box=([0.0], [L]))
        material = gimpx.VonMises(1000.0, 0.0, 1.0, hardening=H)
        points.state = material.initial_state(points.count)
        points.state["sigma_y0"][np.abs(points.x[:, 0] - 5.0) < 0.5] = 0.9
        return points, material

    def phase(points, material, left, right, steps):
        points.x0 = points.x.copy()  # the ends' displacements from here
        ends = [int(points.ids[np.argmin(points.x[:, 0])]),
                int(points.ids[np.argmax(points.x[:, 0])])]
        effects = [gimpx.ParticleDisplacement([0], value=left, ids=[ends[0]], name="left"),
                   gimpx.ParticleDisplacement([0], value=right, ids=[ends[1]], name="right"),
                   GradientPlasticity.from_band_width(1.0, H)]
        scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                            move_points=True, loading=gimpx.Loading(steps=steps))
        solver = scene.run()
        return solver.points, np.array([-r.reactions["right"][0] for r in solver.history])

    p, m = fresh()
    p, _ = phase(p, m, 0.0, -0.0105, 21)  # past the peak (0.009)
    p, reference = phase(p, m, 0.0, -0.002, 4)
    q, m2 = fresh()
    q, _ = phase(q, m2, 0.0, -0.0105, 21)
    q, _ = phase(q, m2, 2.5 * h, 2.5 * h, 5)  # rigid, half a cell a step
    q, moved = phase(q, m2, 0.0, -0.002, 4)
    assert np.abs(moved - reference).max() < 0.01 * reference.min()
    a, b = np.argsort(p.ids), np.argsort(q.ids)
    assert np.mean(q.x[b, 0] - p.x[a, 0]) == pytest.approx(2.5 * h, rel=1e-3)
    kappa_p, kappa_q = p.state["eq_plastic_strain"][a], q.state["eq_plastic_strain"][b]
    assert np.abs(kappa_q - kappa_p).max() < 0.05 * kappa_p.max()
