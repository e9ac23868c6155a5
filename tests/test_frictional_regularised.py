"""The regularised return maps of the frictional materials (Drucker-Prager: cone and apex;
Mohr-Coulomb: main plane, edges and apex): every entry of the coupling and the tangent at
fixed kappa_bar against central differences in every return region, floored and not, 2D and
3D, small strain and through the Hencky update; the local limits (no regularisation: the
local return; kappa_bar at the fixed point kappa_bar = kappa: the local stress; a virgin point
with kappa_bar = 0: the local return with hardening H + H_chi); the coupled tangent of the
assembled [u, kappa_bar] system of a Drucker-Prager block against finite differences; the
Kuhn-Tucker conditions at every point of a softening Drucker-Prager and Mohr-Coulomb band."""

import numpy as np
import pytest

import gimpx
from gimpx import problems
from gimpx.assembly import particle_force, particle_stiffness
from gimpx.errors import GimpxError
from gimpx.kinematics.hencky import hencky_update_numpy, increment_gradient
from gimpx.materials import DruckerPrager, MohrCoulomb
from gimpx.materials import drucker_prager as dp
from gimpx.materials import mohr_coulomb as mc
from gimpx.materials.base import Nonlocal

E, NU, C = 1.0e4, 0.3, 10.0
CHI = 2000.0  # the coupling modulus (> |H|)
H_STEP = 1e-7  # the central-difference step
TOL = 3e-7  # the measured errors of the derivatives reach 1.5e-7
#: (hardening, residual cohesion, dilation angle): hardening, softening onto the floor
#: (a_n up to 0.1 takes c0 + H a_n from 10 down to 0 < 3), no dilation
PARAMETERS = [(300.0, 0.0, 10.0), (-100.0, 3.0, 20.0), (-100.0, 3.0, 0.0)]
DP_REGIONS = (dp.ELASTIC, dp.CONE, dp.APEX)
MC_REGIONS = (mc.ELASTIC, mc.MAIN_PLANE, mc.EDGE_COMPRESSION, mc.EDGE_EXTENSION, mc.APEX)


@pytest.fixture
def rng():
    return np.random.default_rng(23)


def material(kind, H, c_r, psi):
    cls = DruckerPrager if kind == "dp" else MohrCoulomb
    m = cls(E, NU, C, 30.0, psi, hardening=H, residual_cohesion=c_r)
    m.check()
    return m


def regions_of(kind):
    return DP_REGIONS if kind == "dp" else MC_REGIONS


def inputs(rng, m, n, dim):
    """Trial elastic strains that reach every region (a third shifted to tension for the apex,
    a few small ones elastic), a plastic history a_n in [0, 0.1] and kappa_bar near it. In
    plane strain (dim 2) the trial elastic strain has no xz, yz components but a zz one (the
    plastic strain's: eps_e_zz = -eps_p_zz)."""
    x = 3e-3 * rng.normal(size=(n, 3, 3))
    eps = 0.5 * (x + x.transpose(0, 2, 1))
    if dim == 2:
        eps[:, 2, :2] = eps[:, :2, 2] = 0.0
    eps[: n // 3] += 4e-3 * np.eye(3)  # towards the apex
    eps[-n // 10:] *= 0.05  # elastic
    state = m.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 0.1, n)
    kbar = state["eq_plastic_strain"] + 1e-3 * rng.normal(size=n)
    kbar[1::3] += 5e-2  # a micro-force H_chi (a_bar - a) = 100 > c: floored points
    return eps, state, kbar


def sym(dim, i, j):
    """The symmetric unit perturbation of the (i, j) strain component (3, 3)."""
    e = np.zeros((3, 3))
    e[i, j] += 0.5
    e[j, i] += 0.5
    return e


def relative(a, b, axis_size):
    """max over points of |a - b| / max(|b|, scale) for (N, ...) arrays."""
    diff = np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)
    return diff / axis_size


@pytest.mark.parametrize("kind", ["dp", "mc"])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("H,c_r,psi", PARAMETERS)
def test_coupling_and_tangent_against_central_differences(rng, kind, dim, H, c_r, psi):
    """kappa's derivatives with respect to the strain and to kappa_bar, the stress's with
    respect to kappa_bar and the tangent at fixed kappa_bar equal central differences
    (h = 1e-7) in every return region, each of which is hit by several points both floored
    (the micro-force exceeds the strength: the point flows at the residual cohesion,
    independent of kappa_bar) and not; errors relative to the scale of each entry (measured
    up to 1.5e-7: :data:`TOL`). Points within the step of a region boundary or of the floor
    (at most 2 %) see the kink there and are left out. Every plastic point ends on the
    regularised yield surface f = 0 (to 1e-12 of the stress scale)."""
    m = material(kind, H, c_r, psi)
    n = 600
    eps, state, kbar = inputs(rng, m, n, dim)
    reg = Nonlocal(kbar, CHI)
    r = m.update_elastic(eps, state, dim, regularisation=reg)
    c = r.coupling
    regions = m.regions(eps, state, regularisation=reg)

    floored = (regions != 0) & m.floored_by_regularisation(r.state, kbar, CHI)
    # the points whose region and floor stay the same under every perturbation (a point
    # within the step of a region's boundary sees the kink there)
    stable = np.ones(n, dtype=bool)

    def at(eps_, kbar_):
        nonlocal stable
        out = m.update_elastic(eps_, state, dim, regularisation=Nonlocal(kbar_, CHI))
        here = m.regions(eps_, state, regularisation=Nonlocal(kbar_, CHI))
        floor = (here != 0) & m.floored_by_regularisation(out.state, kbar_, CHI)
        stable &= (here == regions) & (floor == floored)
        return out

    up, down = at(eps, kbar + H_STEP), at(eps, kbar - H_STEP)
    errors = {
        "dkappa_dkbar": relative((up.coupling.kappa - down.coupling.kappa)[:, None] / (2 * H_STEP),
                                 c.dkappa_dkbar[:, None], 1.0),
        "dstress_dkbar": relative((up.stress - down.stress)[:, :dim, :dim] / (2 * H_STEP),
                                  c.dstress_dkbar, CHI),
    }
    fd_k = np.zeros((n, dim, dim))
    fd_t = np.zeros((n, dim, dim, dim, dim))
    for i in range(dim):
        for j in range(dim):
            e = H_STEP * sym(dim, i, j)
            up, down = at(eps + e, kbar), at(eps - e, kbar)
            fd_k[:, i, j] = (up.coupling.kappa - down.coupling.kappa) / (2 * H_STEP)
            fd_t[..., i, j] = (up.stress - down.stress)[:, :dim, :dim] / (2 * H_STEP)
    # the exact d kappa / d eps is symmetric: its contraction with sym(i, j) is its (i, j) entry
    errors["dkappa_dstrain"] = relative(fd_k, c.dkappa_dstrain, 1.0)
    errors["tangent"] = relative(fd_t, r.tangent, E)
    assert np.count_nonzero(~stable) <= n // 50, np.count_nonzero(~stable)
    for region in regions_of(kind):
        for kind_of_point in ([~floored] if region == 0 else [floored, ~floored]):
            part = (regions == region) & kind_of_point & stable
            assert np.count_nonzero(part) >= 3, (region, np.bincount(regions))
            for name, err in errors.items():
                assert err[part].max() < TOL, (region, name, err[part].max())
    elastic = regions == 0
    assert np.array_equal(c.kappa[elastic], state["eq_plastic_strain"][elastic])
    assert not np.any(c.dkappa_dkbar[elastic]) and not np.any(c.dstress_dkbar[elastic])
    # a floored point flows at the residual strength, independent of kappa_bar
    assert not np.any(c.dkappa_dkbar[floored]) and not np.any(c.dstress_dkbar[floored])
    flowed = (regions != 0) & (c.kappa > state["eq_plastic_strain"]) & ~floored
    assert np.all(c.dkappa_dkbar[flowed] > 0.0)  # a larger kappa_bar lets more flow
    # consistency: every plastic point ends on the regularised (floored) yield surface
    f = m.regularised_yield_function(r.stress, r.state, kbar, CHI, dim)
    assert np.abs(f[regions != 0]).max() < 1e-12 * np.abs(r.stress).max()
    assert f[elastic].max() < 0.0
    # the plane-strain response is the restriction of the 3D one
    if dim == 2:
        r3 = m.update_elastic(eps, state, 3, regularisation=reg)
        np.testing.assert_array_equal(r3.tangent[:, :2, :2, :2, :2], r.tangent)
        np.testing.assert_array_equal(r3.coupling.dkappa_dstrain[:, :2, :2], c.dkappa_dstrain)


@pytest.mark.parametrize("kind", ["dp", "mc"])
@pytest.mark.parametrize("H,c_r,psi", PARAMETERS)
def test_no_regularisation_and_the_fixed_point_are_the_local_return(rng, kind, H, c_r, psi):
    """Without regularisation the update carries no coupling; the fixed point kappa(kappa_bar)
    = kappa_bar (by the iteration kappa_bar <- kappa(kappa_bar) from a_n, a contraction:
    0 <= d kappa / d kappa_bar < 1) gives the local return's stress and kappa (to 1e-10
    relative) in every region. Without dilation (psi = 0) the apex return keeps a, so kappa
    jumps where the cone (or plane) return meets the apex and some apex points have no fixed
    point: there the check covers the points whose iteration settled."""
    m = material(kind, H, c_r, psi)
    n = 300
    eps, state, _ = inputs(rng, m, n, 3)
    local = m.update_elastic(eps, state, 3)
    assert local.coupling is None
    kbar = state["eq_plastic_strain"].copy()
    for _ in range(200):
        r = m.update_elastic(eps, state, 3, regularisation=Nonlocal(kbar, CHI))
        assert np.all((r.coupling.dkappa_dkbar >= 0.0) & (r.coupling.dkappa_dkbar < 1.0))
        gap = r.coupling.kappa - kbar
        kbar = r.coupling.kappa
    fixed = np.abs(gap) < 1e-15
    regions = m.regions(eps, state)
    APEX = dp.APEX if kind == "dp" else mc.APEX
    apex = regions == APEX
    if psi > 0.0:
        assert np.all(fixed)
    else:  # the apex keeps a (no volumetric flow), so kappa jumps at its boundary
        assert np.all(fixed[~apex]) and np.count_nonzero(fixed[apex]) >= 3
    for region in regions_of(kind):
        assert np.count_nonzero(fixed & (regions == region)) >= 3, (region, np.bincount(regions))
    scale = np.abs(local.stress).max()
    assert np.abs(r.stress - local.stress)[fixed].max() < 1e-10 * scale
    assert np.abs(r.coupling.kappa - local.state["eq_plastic_strain"])[fixed].max() < 1e-12
    # a larger kappa_bar weakens the point (the cohesion c(a) + H_chi (a - a_bar)): it flows more
    strong = m.update_elastic(eps, state, 3, regularisation=Nonlocal(
        state["eq_plastic_strain"], CHI))
    weak = m.update_elastic(eps, state, 3, regularisation=Nonlocal(
        state["eq_plastic_strain"] + 1e-3, CHI))
    more = weak.state["eq_plastic_strain"] - strong.state["eq_plastic_strain"]
    if psi == 0.0:  # (except where one of them is at the apex, which keeps a)
        more = more[(m.regions(eps, state, Nonlocal(state["eq_plastic_strain"], CHI)) != APEX)
                    & (m.regions(eps, state, Nonlocal(state["eq_plastic_strain"] + 1e-3, CHI))
                       != APEX)]
    assert more.min() >= -1e-15 and np.count_nonzero(more > 1e-6) >= n // 3


@pytest.mark.parametrize("kind", ["dp", "mc"])
@pytest.mark.parametrize("H,c_r,psi", PARAMETERS)
def test_virgin_point_with_zero_kappa_bar_is_the_local_return_with_hardening_h_plus_chi(
        rng, kind, H, c_r, psi):
    """From the virgin state (a_n = 0) with a_bar = 0 the regularised cohesion is c0 + (H +
    H_chi) a (above the residual at these strains): the local return of the material with
    hardening H + H_chi, stress, tangent and a to 1e-12 relative, in every region (measured:
    equal to the last digit)."""
    m = material(kind, H, c_r, psi)
    stiffer = material(kind, H + CHI, c_r, psi)
    n = 300
    eps, _, _ = inputs(rng, m, n, 3)
    state = m.initial_state(n)
    r = m.update_elastic(eps, state, 3, regularisation=Nonlocal(np.zeros(n), CHI))
    local = stiffer.update_elastic(eps, state, 3)
    regions = stiffer.regions(eps, state)
    for region in regions_of(kind):
        assert np.count_nonzero(regions == region) >= 3, (region, np.bincount(regions))
    assert np.abs(r.stress - local.stress).max() < 1e-12 * np.abs(local.stress).max()
    assert np.abs(r.tangent - local.tangent).max() < 1e-12 * E
    np.testing.assert_allclose(r.state["eq_plastic_strain"], local.state["eq_plastic_strain"],
                               rtol=1e-12, atol=1e-15)
    assert not np.any(m.floored_by_regularisation(r.state, np.zeros(n), CHI))


def fd_stiffness(m, G_n, du, F_n, be_n, v_n, state, dim, reg):
    def force(d):
        r = hencky_update_numpy(m, increment_gradient(G_n, d), G_n, F_n, be_n, v_n, state, dim,
                                reg)
        return particle_force(r.gradients, r.stress, r.volume)

    n, nn, d = du.shape
    K = np.zeros((n, nn * d, nn * d))
    for col in range(nn * d):
        e = np.zeros(nn * d)
        e[col] = H_STEP
        e = e.reshape(nn, d)
        K[:, :, col] = (force(du + e) - force(du - e)) / (2 * H_STEP)
    return K


@pytest.mark.parametrize("kind", ["dp", "mc"])
@pytest.mark.parametrize("dim,nn", [(2, 9), (3, 8)])
def test_hencky_coupling_and_stiffness_against_central_differences(rng, kind, dim, nn):
    """Through the Hencky update (log strain, Kirchhoff stress, the current configuration):
    d kappa / d h (h = d(dF) dF^-1), d kappa / d kappa_bar, the Cauchy stress's d sigma /
    d kappa_bar and the particle stiffness at fixed kappa_bar against central differences, at
    |grad du| up to 0.1 on a softening material, over several return regions (measured below
    1e-7 relative)."""
    m = material(kind, -100.0, 3.0, 10.0)
    n = 40
    G_n = rng.normal(size=(n, nn, dim))
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    F_n[:, :dim, :dim] += 0.05 * rng.normal(size=(n, dim, dim))
    be_n = F_n @ F_n.transpose(0, 2, 1)
    v_n = rng.uniform(0.5, 2.0, n)
    du = 4e-3 * rng.normal(size=(n, nn, dim))
    du[: n // 3] += 6e-3 * np.broadcast_to(np.eye(dim)[None, :1], (n // 3, nn, dim))
    state = m.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 0.1, n)
    kbar = state["eq_plastic_strain"] + 1e-3 * rng.normal(size=n)
    grad = increment_gradient(G_n, du)

    def run(g, kb, d=None):
        return hencky_update_numpy(m, g, G_n, F_n, be_n, v_n, state, dim, Nonlocal(kb, CHI))

    r = run(grad, kbar)
    dF = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    dF[:, :dim, :dim] += grad
    b_tr = dF @ be_n @ dF.transpose(0, 2, 1)
    lam, q = np.linalg.eigh(b_tr)
    eps_tr = np.einsum("pia,pa,pja->pij", q, 0.5 * np.log(lam), q)
    regions = m.regions(eps_tr, state, Nonlocal(kbar, CHI))
    assert len(set(regions.tolist()) - {0}) >= 2, np.bincount(regions)
    assert np.count_nonzero(r.coupling.dkappa_dkbar) >= n // 2
    inverse = np.linalg.inv(dF)[:, :dim, :dim]
    for k in range(dim):
        for mm in range(dim):
            e = np.zeros((dim, dim))
            e[k, mm] = H_STEP
            fd = (run(grad + e, kbar).coupling.kappa - run(grad - e, kbar).coupling.kappa) / (
                2 * H_STEP)
            exact = np.einsum("pl,pl->p", r.coupling.dkappa_dstrain[:, k, :], inverse[:, mm, :])
            assert np.abs(fd - exact).max() < 1e-7, np.abs(fd - exact).max()
    up, down = run(grad, kbar + H_STEP), run(grad, kbar - H_STEP)
    fd = (up.stress - down.stress)[:, :dim, :dim] / (2 * H_STEP)
    assert np.abs(fd - r.coupling.dstress_dkbar).max() < 1e-7 * CHI
    fd = (up.coupling.kappa - down.coupling.kappa) / (2 * H_STEP)
    assert np.abs(fd - r.coupling.dkappa_dkbar).max() < 1e-7
    K = particle_stiffness(r.gradients, r.tangent, r.volume)
    fd = fd_stiffness(m, G_n, du, F_n, be_n, v_n, state, dim, Nonlocal(kbar, CHI))
    err = np.linalg.norm(K - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    assert np.all(err < 1e-6), err.max()


def test_a_perturbed_coupling_is_caught(rng, monkeypatch):
    """The central differences see a coupling without the chi in d kappa / d kappa_bar: the
    return of the cone with the slope H instead of H + H_chi."""
    m = material("dp", -100.0, 3.0, 10.0)
    eps, state, kbar = inputs(rng, m, 60, 3)
    r = m.update_elastic(eps, state, 3, regularisation=Nonlocal(kbar, CHI))
    up = m.update_elastic(eps, state, 3, regularisation=Nonlocal(kbar + H_STEP, CHI))
    down = m.update_elastic(eps, state, 3, regularisation=Nonlocal(kbar - H_STEP, CHI))
    fd = (up.coupling.kappa - down.coupling.kappa) / (2 * H_STEP)
    cone = m.regions(eps, state, Nonlocal(kbar, CHI)) == dp.CONE
    assert np.abs(fd - r.coupling.dkappa_dkbar)[cone].max() < 1e-8
    eta, xi, eta_bar = m.constants
    G, K = m.shear_modulus, m.bulk_modulus
    wrong = xi * xi * CHI / (G + K * eta * eta_bar + xi * xi * m.hardening)
    assert np.abs(fd - wrong)[cone].max() > 1e-2


@pytest.mark.parametrize("cls", [DruckerPrager, MohrCoulomb])
def test_regularised_input_is_checked(cls):
    m = cls(E, NU, C, 30.0)
    state = m.initial_state(3)
    eps = np.zeros((3, 3, 3))
    with pytest.raises(GimpxError, match="kappa_bar of shape"):
        m.update_elastic(eps, state, 3, regularisation=Nonlocal(np.zeros(2), CHI))
    with pytest.raises(GimpxError, match="modulus > 0"):
        m.update(eps, state, 2, regularisation=Nonlocal(np.zeros(3), 0.0))
    assert m.hardening_variable == "eq_plastic_strain"


# -- the assembled system and the Kuhn-Tucker conditions in a Drucker-Prager block ------------
def dp_block_material():
    """Drucker-Prager (plane-strain fit, phi = 30, psi = 10) whose cohesion softens from 0.3
    to 0.09 over a = 0.0105 (E = 1000, nu = 0.3: the von Mises band block's elasticity)."""
    return DruckerPrager(1000.0, 0.3, 0.3, 30.0, 10.0, hardening=-20.0, residual_cohesion=0.09)


@pytest.mark.parametrize("finite", [False, True])
def test_coupled_tangent_of_a_drucker_prager_block_against_finite_differences(rng, finite):
    """The assembled matrix of the coupled [u, kappa_bar] system with the regularised
    Drucker-Prager return (material tangent at fixed kappa_bar, coupled blocks from the
    coupling, at finite strain the current configuration) equals central differences of the
    assembled residual at a plastic state with moving points inside a larger grid
    (tests/test_gradient_plasticity.py::test_coupled_tangent_against_finite_differences for
    von Mises; measured 1.1e-8 of the largest entry)."""
    from test_gradient_plasticity import coupled_tangent_mismatch

    problem = problems.shear_band_block(
        3, gradient=True, width=0.6, displacements=[1.4e-3, 1.8e-3, 2.2e-3], empty_cells=1,
        move_points=True, finite_strain=finite, imperfection=0.4, material=dp_block_material())
    solver = gimpx.Solver(problem.scene.validate())
    for k, factor in enumerate(problem.scene.loading.factors(), 1):
        solver.advance(factor, k)
    assert (solver.points.state["eq_plastic_strain"] > 0).sum() > 100
    error_u, error_l, plastic = coupled_tangent_mismatch(solver, rng)
    assert plastic > 50
    assert error_u < 3e-8 and error_l < 3e-8, (error_u, error_l)


@pytest.mark.parametrize("kind", ["dp", "mc"])
def test_kuhn_tucker_in_a_frictional_band(kind):
    """The gradient-regularised frictional block (cohesion softening to a residual, psi = 10)
    in plane-strain compression past the peak, points moving, finite strain, empty cells
    beside it: at every converged step f <= 1e-9 c0 where a point did not flow, no negative
    increment, f = 0 to 1e-9 c0 where it flowed (measured up to 7e-15), the micro-force
    balance below 1e-9; the band forms (elastic unloading outside it, points floored at its
    flanks) and the force softens."""
    m = dp_block_material()
    if kind == "mc":
        m = MohrCoulomb(m.E, m.nu, m.cohesion, 30.0, 10.0, hardening=m.hardening,
                        residual_cohesion=m.residual_cohesion)
    displacements = ([1.0e-3] + list(1.0e-3 + 2e-4 * np.arange(1, 6))
                     + list(2.0e-3 + 1e-3 * np.arange(1, 7)))
    problem = problems.shear_band_block(6, gradient=True, width=0.4,
                                        displacements=displacements, empty_cells=2,
                                        move_points=True, finite_strain=True, material=m)
    solver = problem.scene.run()
    history = solver.history
    force = [-r.reactions["platen"][1] for r in history]
    assert force[-1] < 0.7 * max(force)  # softening
    reports = [r.terms["gradient_plasticity"] for r in history]
    for kt in reports:
        assert kt["max_yield_elastic"] <= 1e-9 and kt["min_increment"] >= 0.0
        assert kt["max_consistency"] <= 1e-9 and kt["balance"] <= 1e-9
    last = reports[-1]
    assert 0 < last["plastic_points"] < 0.8 * solver.points.count
    assert max(kt["floored_points"] for kt in reports) > 10


def test_gradient_effect_checks_a_frictional_material():
    """GradientPlasticity.check reads the softening of the frictional materials from their
    ``hardening`` (the cohesion's slope): the default modulus is 10 |H|, a modulus below |H|
    is refused; a material with a hardening variable but without the rest of the interface
    is refused, naming what it lacks."""
    problem = problems.shear_band_block(3, gradient=True, material=dp_block_material())
    problem.scene.validate()
    term = next(e for e in problem.scene.effects if isinstance(e, gimpx.GradientPlasticity))
    assert term.modulus == pytest.approx(200.0)
    problem = problems.shear_band_block(3, gradient=True, material=dp_block_material())
    problem.scene.effects[-1].modulus_given = 10.0
    with pytest.raises(GimpxError, match="must exceed the softening modulus"):
        problem.scene.validate()

    class Partial(DruckerPrager):
        def __getattribute__(self, name):
            if name == "floored_by_regularisation":
                raise AttributeError(name)
            return super().__getattribute__(name)

    partial = Partial(1000.0, 0.3, 0.3, 30.0, hardening=-20.0, residual_cohesion=0.09)
    problem = problems.shear_band_block(3, gradient=True, material=partial)
    with pytest.raises(GimpxError, match="lacks floored_by_regularisation"):
        problem.scene.validate()


# -- the band's inclination: bifurcation of the continuum tangent and the demo ---------------
def rudnicki_rice_critical_hardening(G, nu, mu, beta, N):
    """Rudnicki & Rice (1975), eq. 18: the critical plastic modulus of a Drucker-Prager
    material, h_crit / G = (1 + nu) / (9 (1 - nu)) (beta - mu)^2 - (1 + nu) / 2
    (N + (beta + mu) / 3)^2, with N = s_II / sqrt(J2) the intermediate principal deviator."""
    return G * ((1 + nu) / (9 * (1 - nu)) * (beta - mu) ** 2
                - (1 + nu) / 2 * (N + (beta + mu) / 3) ** 2)


@pytest.mark.parametrize("phi, psi", [(20.0, 20.0), (30.0, 30.0), (40.0, 40.0), (30.0, 0.0),
                                      (30.0, 10.0), (40.0, 15.0)])
def test_first_band_of_drucker_prager_against_closed_forms(phi, psi):
    """gimpx.analytical.drucker_prager_band (the acoustic tensor of the continuum tangent in
    plastic plane strain) against closed forms: associated flow (psi = phi) bifurcates at the
    peak (h_crit = 0) on the Coulomb planes, 45 + phi / 2; von Mises at 45 degrees; its
    largest h_crit equals Rudnicki & Rice's closed form (1e-9 relative to G), and the angle
    lies between Roscoe's 45 + psi / 2 and Coulomb's. A singular acoustic tensor of the
    explicitly formed C_ep at (angle, h_crit) confirms the scan."""
    from gimpx.analytical import drucker_prager_band, plane_strain_plastic_stress
    from gimpx.materials.drucker_prager import cone_constants

    G, nu = 1000.0 / 2.6, 0.3
    mu, _ = cone_constants(phi, "plane_strain")
    beta, _ = cone_constants(psi, "plane_strain")
    angle, h_crit = drucker_prager_band(nu, mu, beta, G)
    s = plane_strain_plastic_stress(beta)
    N = np.sort(np.linalg.eigvalsh(s))[1]
    assert h_crit == pytest.approx(rudnicki_rice_critical_hardening(G, nu, mu, beta, N),
                                   abs=1e-9 * G)
    assert 45.0 + psi / 2.0 - 1e-3 <= angle <= 45.0 + phi / 2.0 + 1e-3
    if psi == phi:
        assert abs(h_crit) < 1e-9 * G and angle == pytest.approx(45.0 + phi / 2.0, abs=2e-3)
    else:
        assert h_crit > 0.0  # a non-associated band forms before the peak
    # C_ep at h_crit: its acoustic tensor for the band's normal is singular
    eye = np.eye(3)
    lam = 2 * G * nu / (1 - 2 * nu)
    C = lam * np.einsum("ij,kl->ijkl", eye, eye) + G * (
        np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye))
    n, m = s / 2 + mu / 3 * eye, s / 2 + beta / 3 * eye
    cm, nc = np.einsum("ijkl,kl->ij", C, m), np.einsum("ij,ijkl->kl", n, C)
    C_ep = C - np.einsum("ij,kl->ijkl", cm, nc) / (np.sum(n * cm) + h_crit)
    t = np.radians(angle)
    normal = np.array([-np.sin(t), np.cos(t), 0.0])
    acoustic = np.einsum("i,ijkl,l->jk", normal, C_ep, normal)[:2, :2]
    assert abs(np.linalg.det(acoustic)) < 1e-6 * np.linalg.det(
        np.einsum("i,ijkl,l->jk", normal, C, normal)[:2, :2])
    vm_angle, vm_h = drucker_prager_band(nu, 0.0, 0.0, G)
    assert vm_angle == pytest.approx(45.0, abs=2e-3) and abs(vm_h) < 1e-9 * G


def test_dp_band_developed_band_lies_between_roscoe_and_coulomb():
    """demos/dp_band.py reduced to its coarsest grid (10 x 20 cells, the stored run's first):
    the developed band (the last step's increment of a) is inclined between Roscoe's 50 and
    Coulomb's 60 degrees, within 4 degrees of the first band of the material's own tangent
    (53.96; measured 57.4 here, 54.1 and 53.5 on 20 x 40 and 30 x 60), while the band of the
    accumulated a stays at the inclination of its onset at the peak, below Roscoe's (measured
    47.3); Kuhn-Tucker at every step."""
    from demos import dp_band as demo

    r = demo.run(10, demo.PSI)
    reference = demo.localisation()
    assert r["failure"] is None
    assert reference["angle_deg"] == pytest.approx(53.96, abs=0.01)
    assert reference["h_model"] < reference["h_crit"]  # softening beyond the bifurcation
    active = r["active_band"]["inclination"]
    assert 50.0 < active < 60.0 and abs(active - reference["angle_deg"]) < 4.0, active
    assert 46.5 < r["band"]["inclination"] < 48.5
    kt = r["kuhn_tucker"]
    assert kt["max_yield_elastic"] <= 1e-9 and kt["min_increment"] >= 0.0
    assert kt["max_consistency"] <= 1e-12


def test_dp_band_in_the_mpm_proper_forms_at_the_bifurcation_angle():
    """demos/dp_band.py ``--mpm`` reduced to its coarsest grid (10 x 20 cells): moving points,
    Hencky finite strain, two columns of empty cells beyond the free side and the platen on
    the top row of particles. The developed band lies between Roscoe's 50 and Coulomb's 60
    degrees, within half a degree of the first band of the material's own tangent (53.96;
    measured 53.8); the band of a at its onset angle (measured 47.6); the platen's points
    moved with it; Kuhn-Tucker at every step."""
    from demos import dp_band as demo

    r = demo.run(10, demo.PSI, mpm=True)
    assert r["failure"] is None
    active = r["active_band"]["inclination"]
    assert 50.0 < active < 60.0
    assert abs(active - demo.localisation()["angle_deg"]) < 0.5, active
    assert 46.5 < r["band"]["inclination"] < 48.5
    top = r["_x0"][:, 1] > 2.0 - 1.0 / 60.0  # the platen's row (3 points per cell)
    moved = r["_x"][top, 1] - r["_x0"][top, 1]
    assert np.allclose(moved, -max(demo.DISPLACEMENTS), rtol=2e-3), moved.min()
    kt = r["kuhn_tucker"]
    assert kt["max_yield_elastic"] <= 1e-9 and kt["min_increment"] >= 0.0
    assert kt["max_consistency"] <= 1e-12
