"""Gradient elasto-plasticity (seed sec. 3.2, eqs 22-32): derivatives, the coupled Jacobian,
the 1D softening bar against its closed form, and the consistency limits."""

import numpy as np
import pytest

import gimpx
from gimpx import problems
from gimpx.assembly import particle_force, particle_stiffness
from gimpx.basis.hermite import HermiteSpace
from gimpx.gradient import GradientPlasticity, cell_mean, gradient_update
from gimpx.gradient.kernels import coupled_blocks


def random_state(rng, material, n, dim):
    state = material.initial_state(n)
    state["laplacian_kappa"] = rng.uniform(-1, 1, n) * 1e-3
    state["eq_plastic_strain"] = rng.uniform(0, 1e-3, n)
    strain = np.zeros((n, 3, 3))
    e = rng.uniform(-3e-3, 3e-3, (n, dim, dim))
    strain[:, :dim, :dim] = 0.5 * (e + e.transpose(0, 2, 1))
    if dim == 1:
        strain[:, 0, 0] = np.abs(strain[:, 0, 0]) + 2e-3
    return state, strain


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_particle_derivatives_against_finite_differences(rng, dim):
    material = gimpx.VonMises(1000.0, 0.3, 1.0, hardening=-50.0)
    n, c, h = 6, 0.5, 1e-8
    state, strain = random_state(rng, material, n, dim)
    dk = rng.uniform(1e-5, 3e-4, n)
    lap = rng.uniform(-1, 1, n)
    plastic = np.ones(n, bool)
    r = gradient_update(material, strain, state, dk, lap, plastic, c, dim)
    for i in range(dim):
        for j in range(dim):
            ep, em = strain.copy(), strain.copy()
            ep[:, i, j] += h / 2
            ep[:, j, i] += h / 2
            em[:, i, j] -= h / 2
            em[:, j, i] -= h / 2
            rp = gradient_update(material, ep, state, dk, lap, plastic, c, dim)
            rm = gradient_update(material, em, state, dk, lap, plastic, c, dim)
            fd = (rp.stress[:, :dim, :dim] - rm.stress[:, :dim, :dim]) / (2 * h)
            exact = 0.5 * (r.tangent[:, :, :, i, j] + r.tangent[:, :, :, j, i])
            assert np.abs(fd - exact).max() < 1e-8 * material.E
            fdf = (rp.yield_value - rm.yield_value) / (2 * h)
            exactf = 0.5 * (r.yield_strain[:, i, j] + r.yield_strain[:, j, i])
            assert np.abs(fdf - exactf).max() < 1e-8 * material.E
    rp = gradient_update(material, strain, state, dk + h, lap, plastic, c, dim)
    rm = gradient_update(material, strain, state, dk - h, lap, plastic, c, dim)
    fd = (rp.stress[:, :dim, :dim] - rm.stress[:, :dim, :dim]) / (2 * h)
    assert np.abs(fd - r.stress_kappa).max() < 1e-8 * material.E
    assert np.abs((rp.yield_value - rm.yield_value) / (2 * h) - r.yield_kappa).max() < 1e-8 * (
        material.E)
    rp = gradient_update(material, strain, state, dk, lap + h, plastic, c, dim)
    assert (rp.yield_value - r.yield_value) / h == pytest.approx(np.full(n, c), rel=1e-6)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_derivatives_with_the_cell_mean_in_the_elastic_law(rng, dim):
    """With a separate increment in the elastic law (the cell mean), stress_kappa and
    yield_kappa_mean are the derivatives with respect to it, yield_kappa the one with respect
    to the point value (the hardening only), and kappa follows the point value."""
    material = gimpx.VonMises(1000.0, 0.3, 1.0, hardening=-50.0)
    n, c, h = 6, 0.5, 1e-8
    state, strain = random_state(rng, material, n, dim)
    dk, mean = rng.uniform(1e-5, 3e-4, n), rng.uniform(1e-5, 3e-4, n)
    lap = rng.uniform(-1, 1, n)
    plastic = np.ones(n, bool)

    def update(point, elastic):
        return gradient_update(material, strain, state, point, lap, plastic, c, dim,
                               dkappa_stress=elastic)

    r = update(dk, mean)
    assert np.allclose(r.state["eq_plastic_strain"], state["eq_plastic_strain"] + dk)
    rp, rm = update(dk, mean + h), update(dk, mean - h)
    fd = (rp.stress[:, :dim, :dim] - rm.stress[:, :dim, :dim]) / (2 * h)
    assert np.abs(fd - r.stress_kappa).max() < 1e-8 * material.E
    fd = (rp.yield_value - rm.yield_value) / (2 * h)
    assert np.abs(fd - r.yield_kappa_mean).max() < 1e-8 * material.E
    rp, rm = update(dk + h, mean), update(dk - h, mean)
    assert np.abs(rp.stress - rm.stress).max() == 0.0
    fd = (rp.yield_value - rm.yield_value) / (2 * h)
    assert np.abs(fd - r.yield_kappa).max() < 1e-8 * material.E
    assert np.allclose(r.yield_kappa, 50.0)  # -H: the hardening part only


@pytest.mark.parametrize("dim, plastic_strain, form", [
    (1, "point", "laplacian"), (1, "cell", "laplacian"), (1, "cell", "gradient"),
    (2, "point", "gradient"), (2, "cell", "gradient"), (2, "cell", "laplacian")])
def test_coupled_jacobian_against_finite_differences(rng, dim, plastic_strain, form):
    """The assembled [u, kappa] Jacobian (eqs 30-32) is the derivative of the residual, with
    the point or the cell-mean plastic strain in the elastic law and either form of the
    gradient term; a fifth of the points are elastic (the cell means are over plastic ones)."""
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [2.0] + [1.0] * (dim - 1),
                                    [4] + [2] * (dim - 1))
    points = gimpx.MaterialPoints.seed(grid, 4 if dim == 1 else 3, 0.0)
    nu0 = 0.0 if dim == 1 else 0.3
    material = gimpx.VonMises(1000.0, nu0, 1.0, hardening=-200.0)
    state = material.initial_state(points.count)
    state["laplacian_kappa"] = np.zeros(points.count)
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    hv = HermiteSpace(grid).evaluate(points.x)
    nu = grid.space.dofmap.index_map.size_local * dim
    nl = int(hv.dofs.max()) + 1
    c = 3.0
    plastic = rng.uniform(size=points.count) > 0.2
    u_dofs = (stencil.nodes[:, :, None] * dim + np.arange(dim)).reshape(points.count, -1)
    grad_h = hv.gradients if form == "gradient" else None

    def residual(x):
        du, dl = x[:nu], x[nu:]
        grad = stencil.gradient(du.reshape(-1, dim))
        strain = np.zeros((points.count, 3, 3))
        strain[:, :dim, :dim] = 0.5 * (grad + grad.transpose(0, 2, 1))
        dk, grad_dk, lap = hv.field(dl)
        mean = None
        if plastic_strain == "cell":
            mean = cell_mean(dk, hv.cell_index, points.volume, plastic)
        g = gradient_update(material, strain, state, dk, lap, plastic, c, dim, grad_dk, mean)
        fu = particle_force(stencil.gradients, g.stress, points.volume)
        ru = np.bincount(u_dofs.ravel(), weights=fu.ravel(), minlength=nu)
        if form == "gradient":
            fl = (-points.volume[:, None] * hv.values * g.local_yield[:, None]
                  + c * np.where(plastic, points.volume, 0.0)[:, None]
                  * np.einsum("pbj,pj->pb", hv.gradients, grad_dk))
        else:
            fl = -points.volume[:, None] * hv.values * g.yield_value[:, None]
        rl = np.bincount(hv.dofs.ravel(), weights=fl.ravel(), minlength=nl)
        return np.concatenate([ru, rl]), g

    x = np.concatenate([rng.uniform(0, 2e-3, nu), rng.uniform(0, 1e-3, nl)])
    _, g = residual(x)
    ku = particle_stiffness(stencil.gradients, g.tangent, points.volume)
    h_mean = None
    if plastic_strain == "cell":
        h_mean = cell_mean(hv.values, hv.cell_index, points.volume, plastic)
    kul, klu, kll = coupled_blocks(stencil.gradients, points.volume, hv.values, hv.laplacians,
                                   g.stress_kappa, g.yield_strain, g.yield_kappa,
                                   np.where(plastic, c, 0.0), grad_h, h_mean,
                                   g.yield_kappa_mean)
    K = np.zeros((nu + nl, nu + nl))
    ld = hv.dofs + nu
    for p in range(points.count):
        K[np.ix_(u_dofs[p], u_dofs[p])] += ku[p]
        if plastic[p]:
            K[np.ix_(u_dofs[p], ld[p])] += kul[p]
            K[np.ix_(ld[p], u_dofs[p])] += klu[p]
            K[np.ix_(ld[p], ld[p])] += kll[p]
    h = 1e-7
    K_fd = np.zeros_like(K)
    for j in range(nu + nl):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        K_fd[:, j] = (residual(xp)[0] - residual(xm)[0]) / (2 * h)
    assert np.abs(K - K_fd).max() < 1e-8 * np.abs(K).max()


def random_blocks_input(rng, n, nn, d, nh):
    return dict(gradients=rng.normal(size=(n, nn, d)), volume=rng.uniform(0.5, 1.0, n),
                h=rng.normal(size=(n, nh)), lap_h=rng.normal(size=(n, nh)),
                stress_kappa=rng.normal(size=(n, d, d)), yield_strain=rng.normal(size=(n, d, d)),
                yield_kappa=rng.normal(size=n), c=rng.uniform(0.0, 2.0, n),
                grad_h=rng.normal(size=(n, nh, d)), h_mean=rng.normal(size=(n, nh)),
                yield_kappa_mean=rng.normal(size=n))


@pytest.mark.parametrize("form", ["gradient", "laplacian"])
def test_grouped_coupled_blocks_are_the_sums_of_the_particle_blocks(rng, form):
    """The compiled group sums of K_ul, K_lu, K_ll equal the sums of coupled_blocks over the
    points of each group, to round-off (groups of 0 to 5 points, in any order)."""
    from gimpx.gradient.kernels import grouped_coupled, grouped_coupled_numpy

    args = random_blocks_input(rng, 40, 9, 2, 16)
    if form == "laplacian":
        args["grad_h"] = None
    order = rng.permutation(40)[:30]
    starts = np.r_[0, np.cumsum(rng.multinomial(30, np.ones(8) / 8))]
    fast = grouped_coupled(**args, order=order, starts=starts)
    reference = grouped_coupled_numpy(**args, order=order, starts=starts)
    per_point = coupled_blocks(**args)
    for g in range(starts.size - 1):
        members = order[starts[g]:starts[g + 1]]
        for k in range(3):
            assert np.allclose(fast[k][g], per_point[k][members].sum(axis=0), atol=1e-12)
            if members.size:
                assert np.allclose(reference[k][g], fast[k][g], atol=1e-12)


def test_assembled_coupled_matrix_equals_the_particle_sum(rng):
    """The monolithic matrix of StencilAssembler (coupled blocks summed per group of points
    sharing stencil and Hermite cell, the pattern preallocated for the expected plastic points
    and their neighbours) equals the dense sum of the particle blocks of the plastic points;
    a plastic set outside the pattern rebuilds it, and preallocated elastic groups add 0."""
    from gimpx.assembly import StencilAssembler

    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.5], [4, 6])
    points = gimpx.MaterialPoints.seed(grid, 3, 0.0)
    n = points.count
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    hv = HermiteSpace(grid).evaluate(points.x)
    left = np.flatnonzero(points.x[:, 0] < 0.3)
    asm = StencilAssembler(grid, stencil, HermiteSpace(grid), hv.dofs, coupled_points=left)
    reserved = asm.coupled_pattern.size
    assert 0 < reserved < asm.coupled_slot.size
    nn, d, nh = stencil.gradients.shape[1], 2, hv.dofs.shape[1]
    args = random_blocks_input(rng, n, nn, d, nh)
    args["gradients"] = stencil.gradients
    ne = nn * d
    k_local = np.zeros((asm.group_starts.size - 1, ne, ne))
    diagonal = np.zeros(asm.n_local_rows)
    for plastic in (left[::2], np.flatnonzero(points.x[:, 1] > 0.8)):  # inside, then outside
        groups, blocks = asm.coupled_group_blocks(plastic, **args)
        matrix = asm.assemble_matrix(k_local, diagonal, blocks, groups)
        dense = np.zeros((asm.n_global_rows,) * 2)
        for k_ul, k_lu, k_ll, p in zip(*coupled_blocks(**{k: v[plastic] if v is not None
                                                          else None for k, v in args.items()}),
                                       plastic, strict=True):
            gu, gl = asm.global_dofs[asm.local_dofs[p]], asm.l_global[hv.dofs[p]]
            dense[np.ix_(gu, gl)] += k_ul
            dense[np.ix_(gl, gu)] += k_lu
            dense[np.ix_(gl, gl)] += k_ll
        assert np.allclose(matrix.convert("dense").getDenseArray(), dense, atol=1e-12)
    assert asm.coupled_pattern.size > reserved  # the second set was not reserved: rebuilt


def run_bar(cells, **kwargs):
    c = GradientPlasticity.from_band_width(1.0, -50.0).c
    problem = problems.softening_bar_problem(cells, gradient_c=c, **kwargs)
    scene, b = problem.scene, problem.parameters
    solver = scene.run()
    u = scene.loading.factors() * b["end_displacement"]
    sigma = np.array([-r.reactions["end"][0] for r in solver.history])
    exact = problems.softening_bar_stress(u, b["length"], b["E"], b["sigma_y_weak"], b["H"],
                                          b["w"])
    return scene, b, solver, sigma, exact


def test_softening_bar_matches_the_closed_form():
    """w = 2 pi sqrt(-c/H) = 1 spans 32 cells: the load-displacement curve within 0.5% of
    the closed form (measured 0.26% of sigma_y_weak; 1.7% with the point plastic strain in the
    elastic law), the plastic zone within one cell of w (measured 0.992 w), the cosine profile
    within 1.5% of its peak (measured 0.47%)."""
    scene, b, solver, sigma, exact = run_bar(320)
    assert np.abs(sigma - exact).max() < 0.005 * b["sigma_y_weak"]
    kappa = solver.points.state["eq_plastic_strain"]
    x = solver.points.x0[:, 0]
    zone = x[kappa > 0]
    h = scene.grid.spacing[0]
    assert abs((zone.max() - zone.min()) - 1.0) < h
    profile = problems.softening_bar_kappa(x, sigma[-1], b["length"], b["sigma_y_weak"], b["H"],
                                           b["w"])
    assert np.abs(kappa - profile).max() < 0.015 * profile.max()
    for record in solver.history:
        assert record.iterations <= 3


def test_softening_bar_converges_under_refinement():
    """Four grids (w over 8, 16, 32, 64 cells), 4 points per cell, cell-mean plastic strain.
    The Laplacian form's curve error falls at order ~2 (measured 0.054, 0.015, 0.0039,
    0.0010 % of sigma_y_weak); the gradient form (the default) is within 0.5 % on every grid
    (measured 0.21, 0.25, 0.26, 0.27 %): its error is that of the particle quadrature of the
    integration by parts, which falls with the points per cell, not with h
    (test_gradient_form_error_falls_with_the_points_per_cell)."""
    errors = {"laplacian": [], "gradient": []}
    for form, by_grid in errors.items():
        for cells in (80, 160, 320, 640):
            scene, b, solver, sigma, exact = run_bar(cells, gradient_form=form)
            by_grid.append(np.abs(sigma - exact).max() / b["sigma_y_weak"])
    e = np.array(errors["laplacian"])
    orders = np.log2(e[:-1] / e[1:])
    assert np.all(orders > 1.5), orders
    assert e[1] < 5e-4  # 16 cells per w
    assert max(errors["gradient"]) < 5e-3, errors["gradient"]


def test_gradient_form_error_falls_with_the_points_per_cell():
    """16 cells per w: with the gradient form the curve error is 1.10, 0.25, 0.041, 0.012 % of
    sigma_y_weak for 3, 4, 6, 8 points per cell (order ~4 in 1/points), the particle
    quadrature error of sum v (h c lap kappa + c grad h . grad kappa) = 0; the Laplacian form,
    which needs no integration by parts, is within 0.03 % for all (measured 0.027 % at 3)."""
    errors = {}
    for form in ("gradient", "laplacian"):
        for ppc in (3, 4, 6, 8):
            scene, b, _, sigma, exact = run_bar(160, points_per_cell=ppc, gradient_form=form)
            errors[form, ppc] = np.abs(sigma - exact).max() / b["sigma_y_weak"]
    g = [errors["gradient", n] for n in (3, 4, 6, 8)]
    assert np.all(np.diff(g) < 0), g
    assert np.log(g[0] / g[-1]) / np.log(8 / 3) > 3.0, g
    assert max(errors["laplacian", n] for n in (3, 4, 6, 8)) < 3e-4


def test_point_plastic_strain_acts_as_an_extra_gradient_term():
    """The GIMP strain of a cell is constant (uGIMP, domains inside the cells); a plastic
    strain varying inside the cell (the cubic multiplier at the points) makes the elastic strain
    take the difference, E (kappa - cell mean), which in the weak consistency condition acts as
    an extra gradient coefficient E h^2 / 12: the zone responds as if it were
    w sqrt(1 + E h^2 / (12 c)) wide. With the point plastic strain, 8 points per cell and
    16 cells per w the post-peak slope gives 1.117 w (predicted 1.121 w, measured curve error
    7.4 %); the cell mean in the elastic law (the default) gives 0.9998 w (error 0.012 %)."""
    c = GradientPlasticity.from_band_width(1.0, -50.0).c
    widths = {}
    for strain in ("point", "cell"):
        scene, b, solver, sigma, exact = run_bar(160, points_per_cell=8, plastic_strain=strain)
        u = scene.loading.factors() * b["end_displacement"]
        slope = np.polyfit(u[-5:], sigma[-5:], 1)[0]
        widths[strain] = (1.0 / slope - b["length"] / b["E"]) * b["H"]  # 1/slope = L/E + w/H
    h = scene.grid.spacing[0]
    predicted = np.sqrt(1.0 + b["E"] * h * h / (12.0 * c))
    assert abs(widths["point"] / predicted - 1.0) < 0.01, (widths, predicted)
    assert abs(widths["cell"] - 1.0) < 1e-3, widths


def test_homogeneous_hardening_equals_the_local_model_for_any_c():
    """No gradient of kappa: the gradient model is the local model, whatever c."""
    def bar(c):
        scene = problems.softening_bar(40, gradient_c=c, hardening=100.0, sigma_y_weak=1.0,
                                       end_displacement=0.03, steps=10)
        solver = scene.run()
        return np.array([r.reactions["end"][0] for r in solver.history]), solver

    local_scene = problems.softening_bar(40, hardening=100.0, sigma_y_weak=1.0,
                                         end_displacement=0.03, steps=10)
    local = local_scene.run()
    local_force = np.array([r.reactions["end"][0] for r in local.history])
    for c in (0.0, 0.1, 10.0):
        force, solver = bar(c)
        assert np.allclose(force, local_force, rtol=1e-9)
        assert np.allclose(solver.points.state["eq_plastic_strain"],
                           local.points.state["eq_plastic_strain"], rtol=1e-8)


def test_small_c_approaches_the_local_model():
    """Hardening bar with a weak zone, c -> 0: the end force tends to the local one. The C1
    multiplier vanishes with its slope at the zone boundary, so the limit needs the grid to
    resolve that boundary layer too: the gap falls with c and with h (measured 0.0015, 0.0007,
    0.0004 of sigma for 80, 160, 320 cells at c = 1e-4; 0.0077, 0.0034, 0.0016 with the
    point plastic strain in the elastic law)."""
    def force(cells, c):
        scene = problems.softening_bar(cells, gradient_c=c, hardening=50.0,
                                       end_displacement=0.0098, steps=10)
        return -scene.run().history[-1].reactions["end"][0]

    local = force(80, None)
    by_c = [abs(force(80, c) - local) for c in (1e-1, 1e-2, 1e-4)]
    assert by_c[0] > by_c[1] > by_c[2]
    by_h = [abs(force(n, 1e-4) - force(n, None)) for n in (80, 160, 320)]
    assert by_h[0] > by_h[1] > by_h[2]
    assert by_h[2] < 2e-3 * local


def test_laplacian_and_gradient_forms_agree_as_the_grid_is_refined():
    """The weak consistency with c lap(kappa) (eq 32 as written) and with the term integrated
    by parts (-c grad h . grad kappa, zero boundary term on the fixed zone boundary) are two
    discretisations of one problem: with the point plastic strain in the elastic law too, both
    converge to the closed form (measured at 640 cells: 0.61% and 0.25% of sigma_y_weak)."""
    c = GradientPlasticity.from_band_width(1.0, -50.0).c
    ends = {}
    for form in ("laplacian", "gradient"):
        problem = problems.softening_bar_problem(640, gradient_c=c, gradient_form=form,
                                                 plastic_strain="point")
        solver = problem.scene.run()
        ends[form] = -solver.history[-1].reactions["end"][0]
    b = problem.parameters
    exact = problems.softening_bar_stress(b["end_displacement"], b["length"], b["E"],
                                          b["sigma_y_weak"], b["H"], b["w"])
    assert abs(ends["laplacian"] - exact) < 0.01 * b["sigma_y_weak"]
    assert abs(ends["gradient"] - exact) < 0.005 * b["sigma_y_weak"]


def test_gradient_effect_checks_its_input():
    scene = problems.softening_bar(20, gradient_c=-1.0)
    with pytest.raises(gimpx.GimpxError, match="c must be finite and >= 0"):
        scene.validate()
    scene = problems.softening_bar(20, gradient_c=1.0, plastic_strain="nodal")
    with pytest.raises(gimpx.GimpxError, match="plastic_strain 'nodal' unknown"):
        scene.validate()
    scene = problems.softening_bar(20, gradient_c=1.0)
    scene.material = gimpx.LinearElastic(1000.0, 0.0)
    with pytest.raises(gimpx.GimpxError, match="von_mises"):
        scene.validate()


def test_gradient_bar_through_snap_back_under_indirect_control():
    """H = -200 (w = 1, L/E = 0.01 > w/|H|): the end displacement snaps back on the softening
    branch, so displacement control at the end cannot follow it. A traction at the end with
    indirect control of the elongation across the zone (points at L/2 -+ w) follows the whole
    branch; the load matches sigma = (delta + w sigma_w/H) / (dx/E + w/H) within 1% of
    sigma_w (measured 0.24%, 160 cells; 1.7% with the point plastic strain in the elastic
    law), and the end displacement decreases."""
    H, w, E, L, sw = -200.0, 1.0, 1000.0, 10.0, 0.9
    c = GradientPlasticity.from_band_width(w, H).c
    scene = problems.softening_bar(160, gradient_c=c, hardening=H)
    x = scene.points.x0[:, 0]
    ia, ib = int(np.argmin(np.abs(x - (L / 2 - w)))), int(np.argmin(np.abs(x - (L / 2 + w))))
    dx = x[ib] - x[ia]
    scene.effects[1] = gimpx.Traction(0, L, [1.0])
    scene.loading = gimpx.Loading(steps=24, control=gimpx.IndirectControl(
        ids=[ia, ib], signs=[-1.0, 1.0], component=0, total=0.003))
    solver = gimpx.Solver(scene.validate())
    lam, u_end, delta = [], [], scene.loading.factors()
    for k, target in enumerate(delta, start=1):
        lam.append(solver.advance(target, k).load_factor)
        u_end.append(solver.points.strain[:, 0, 0] @ solver.points.volume)  # = u(L)
    lam, u_end = np.array(lam), np.array(u_end)
    elastic = delta * E / dx
    softening = (delta + w * sw / H) / (dx / E + w / H)
    exact = np.where(elastic <= sw, elastic, softening)
    assert np.abs(lam - exact).max() < 0.01 * sw
    post = (elastic > sw) & (exact < sw - 0.05)  # well into the softening branch
    assert post.sum() >= 8
    assert np.all(np.diff(u_end[post]) < 0)  # snap-back: the end moves back


def test_gradient_effect_needs_enough_points_per_cell():
    c = GradientPlasticity.from_band_width(1.0, -50.0).c
    scene = problems.softening_bar(40, points_per_cell=2, gradient_c=c)
    with pytest.raises(gimpx.GimpxError, match="at least 3 points per cell per direction"):
        scene.validate()
    problems.softening_bar(40, points_per_cell=3, gradient_c=c).validate()
