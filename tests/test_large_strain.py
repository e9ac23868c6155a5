"""Finite strain (updated Lagrangian, Hencky) against closed forms: the references themselves,
the large-strain column under self-weight, Newton's order, objectivity under a prescribed
90-degree rotation, and the large-deflection cantilever against the elastica."""


import numpy as np
import pytest

import gimpx
from gimpx.analytical import (
    elastica_shape,
    elastica_shooting,
    elastica_tip,
    hencky_column_displacement,
    hencky_column_displacement_error,
    hencky_column_settlement,
    hencky_column_stretch,
    lambert_w,
)
from gimpx.errors import GimpxError
from gimpx.problems import column_error, run_cantilever, self_weight_column
from gimpx.solver import convergence_rate

E_COL, RHO, G, L0 = 2.5e4, 80.0, 10.0, 10.0


def large_column(cells, scheme="cpgimp", steps=20):
    scene = self_weight_column(2, cells, scheme=scheme, E=E_COL, height=L0, density=RHO, g=G,
                               steps=steps)
    scene.effects.append(gimpx.FiniteStrain())
    return scene


# -- the references ----------------------------------------------------------------------------
def stretch_by_bisection(Y, E=E_COL):
    """lam in (0, 1] with E ln(lam) / lam = -rho g (l0 - Y), by 200 bisections (independent
    of gimpx.analytical's Lambert-W closed form)."""
    target = -RHO * G * (L0 - np.asarray(Y, dtype=float))
    lo, hi = np.full(target.shape, 1e-3), np.ones(target.shape)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        low = E * np.log(mid) / mid < target
        lo, hi = np.where(low, mid, lo), np.where(low, hi, mid)
    return 0.5 * (lo + hi)


def test_lambert_w_solves_w_exp_w():
    q = np.concatenate([np.linspace(-1.0 / np.e, 0.0, 501), np.linspace(0.0, 100.0, 5001),
                        np.logspace(-300, 2, 303)])
    w = lambert_w(q)
    scale = np.maximum(np.abs(q), 1e-300)
    assert np.max(np.abs(w * np.exp(w) - q) / scale) < 1e-14  # measured 4.4e-16
    assert np.all(w >= -1.0)  # principal branch
    assert lambert_w(1.0) == pytest.approx(0.5671432904097838, rel=1e-15)  # omega constant
    assert lambert_w(np.e) == pytest.approx(1.0, rel=1e-15)
    assert lambert_w(-1.0 / np.e) == pytest.approx(-1.0, abs=1e-7)  # sqrt-conditioned there
    with pytest.raises(GimpxError, match="-1/e"):
        lambert_w(-0.5)


def test_column_stretch_is_in_equilibrium():
    """E ln(lam) / lam = sigma_yy = -rho g (l0 - Y) (eq. C1-C2)."""
    Y = np.linspace(0.0, L0, 101)
    lam = hencky_column_stretch(Y, L0, E_COL, RHO, G)
    np.testing.assert_allclose(E_COL * np.log(lam) / lam, -RHO * G * (L0 - Y), rtol=1e-13,
                               atol=1e-10)
    assert lam[-1] == 1.0
    # the physical root: E ln(lam)/lam is increasing for lam < e, so the root of each Y is the
    # one bisection finds on (0, 1]; at the base the column is compressed by 22 %
    np.testing.assert_allclose(lam, stretch_by_bisection(Y), rtol=1e-12)


def test_column_displacement_formula_against_quadrature():
    """u(Y) of (C3) against Gauss-Legendre quadrature of lam - 1 on [0, Y]."""
    t, w = np.polynomial.legendre.leggauss(60)
    for E in (2.5e4, 1e4, 1e6):
        for Y in (0.7, 3.0, 6.5, L0):
            y = 0.5 * Y * (t + 1.0)
            quad = 0.5 * Y * np.sum(w * (hencky_column_stretch(y, L0, E, RHO, G) - 1.0))
            exact = hencky_column_displacement(Y, L0, E, RHO, G)
            assert exact == pytest.approx(quad, rel=1e-12)
    # small-strain limit u = -(rho g / E)(l0 Y - Y^2 / 2), and no cancellation for tiny q
    E = 1e12
    Y = np.linspace(0.0, L0, 11)
    np.testing.assert_allclose(hencky_column_displacement(Y, L0, E, RHO, G),
                               -(RHO * G / E) * (L0 * Y - 0.5 * Y**2), rtol=1e-6)


def test_large_strain_column_settles_more_than_ten_percent():
    """The settlement of (C3) against the integral of 1 - lam over the height, with lam from
    bisection of the equilibrium E ln(lam) / lam = -rho g (l0 - Y) and Gauss-Legendre."""
    t, w = np.polynomial.legendre.leggauss(40)
    for E in (E_COL, 1e6):
        Y = 0.5 * L0 * (t + 1.0)
        quad = 0.5 * L0 * np.sum(w * (1.0 - stretch_by_bisection(Y, E)))
        assert hencky_column_settlement(L0, E, RHO, G) == pytest.approx(quad, rel=1e-10)
    assert hencky_column_settlement(L0, E_COL, RHO, G) > 0.1 * L0  # large strain


def test_elastica_against_tabulated_values():
    """Bisshopp & Drucker (1945): k = P L^2/EI = 1: delta_v/L = 0.3017, delta_h/L = 0.0564;
    k = 10: delta_v/L = 0.8106, delta_h/L = 0.5550 (tip rotation 81.95 degrees). Some
    secondary sources print 0.5545 for the last value; the elastica gives 0.55500 (by quadrature
    and by shooting, agreeing to 1e-13), e.g. x(L)/L = sqrt(2 sin(theta_L)/k) = 0.44500."""
    dv, dh, theta = elastica_tip(np.array([1.0, 10.0]))
    np.testing.assert_allclose(dv, [0.3017, 0.8106], atol=5e-5)
    np.testing.assert_allclose(dh, [0.0564, 0.5550], atol=5e-5)
    assert np.degrees(theta[1]) == pytest.approx(81.95, abs=0.01)
    dv2, dh2, theta2 = elastica_shooting(np.array([1.0, 10.0]), n_steps=2000)
    np.testing.assert_allclose(dv2, dv, atol=1e-11)
    np.testing.assert_allclose(dh2, dh, atol=1e-11)
    np.testing.assert_allclose(theta2, theta, atol=1e-11)
    # small loads: linear beam theory dv = k/3, shortening dh = int theta^2/2 = k^2/15
    dv, dh, _ = elastica_tip(1e-3)
    assert dv == pytest.approx(1e-3 / 3, rel=1e-5) and dh == pytest.approx(1e-6 / 15, rel=1e-3)
    # large loads: the beam hangs vertically below a boundary layer at the clamp,
    # delta_v/L = 1 - int_0^(pi/2) sqrt(1 - sin t) dt / sqrt(2k) = 1 - (2 - sqrt 2)/sqrt k
    k = np.array([50.0, 100.0])
    dv, dh, _ = elastica_tip(k)
    np.testing.assert_allclose(dv, 1.0 - (2.0 - np.sqrt(2.0)) / np.sqrt(k), atol=5e-6)
    np.testing.assert_allclose(dh, 1.0 - np.sqrt(2.0 / k), atol=1e-6)  # sin(theta_L) -> 1
    # the centreline ends at the tip of the shooting solution
    x, y = elastica_shape(10.0)
    dv, dh, _ = elastica_shooting(np.array([10.0]), n_steps=2000)
    assert x[-1] == pytest.approx(1.0 - dh[0], abs=1e-11)
    assert y[-1] == pytest.approx(-dv[0], abs=1e-11)


# -- the large-strain column ---------------------------------------------------------------------
def test_large_strain_column_cpgimp_converges():
    """cpGIMP, 20 load steps, 10/20/40 cells. Measured: stress error e_sigma 7.34e-3,
    2.24e-3, 6.83e-4 (orders 1.71, 1.71); displacement error e_u 4.43e-4, 8.25e-5, 1.50e-5
    (orders 2.43, 2.46). The top settles by 12.4 % of l0. These are the orders of the
    discretisation without stabilisation (``small_supports = "drop"``); with the default
    extension of the small-support nodes above the settling top the displacement errors are
    smaller on every grid (measured 2.96e-4, 6.17e-5, 1.41e-5) and their orders 2.26, 2.13."""
    e_s, e_u = [], []
    for cells in (10, 20, 40):
        scene = large_column(cells)
        scene.small_supports = "drop"
        scene.run()
        e_s.append(column_error(scene, L0, RHO, G))
        e_u.append(hencky_column_displacement_error(scene.points, L0, E_COL, RHO, G))
        top = np.argmax(scene.points.x0[:, 1])
        assert -scene.points.displacement[top, 1] > 0.1 * L0
    order_s = np.log2(np.array(e_s[:-1]) / np.array(e_s[1:]))
    order_u = np.log2(np.array(e_u[:-1]) / np.array(e_u[1:]))
    assert np.all(order_s > 1.5), (e_s, order_s)
    assert np.all(order_u > 2.2), (e_u, order_u)
    assert e_s[-1] < 7.0e-4 and e_u[-1] < 1.55e-5, (e_s, e_u)  # measured 6.83e-4, 1.50e-5


def test_large_strain_column_mpm_does_not_converge():
    """Standard MPM with cell crossing (the contrast): errors stay near 10 % (measured
    e_sigma 0.102, 0.098; e_u 0.067, 0.091 on 10 and 20 cells)."""
    e_s = []
    for cells in (10, 20):
        scene = large_column(cells, scheme="mpm")
        scene.run()
        e_s.append(column_error(scene, L0, RHO, G))
    assert min(e_s) > 0.05


# -- Newton ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["cpgimp", "ugimp"])
def test_newton_is_quadratic_in_large_strain_steps(scheme):
    """Every one of the 20 steps of the column (20 cells) converges quadratically: measured
    observed order 1.96-2.04 (cpGIMP), 1.97-2.07 (uGIMP) from the last three residuals."""
    solver = large_column(20, scheme=scheme).run()
    assert len(solver.history) == 20
    rates = [convergence_rate(r.residuals) for r in solver.history]
    assert min(rates) >= 1.8, rates
    assert all(r.iterations <= 4 and r.cuts == 0 for r in solver.history)


# -- objectivity ----------------------------------------------------------------------------------
THETA = 0.5 * np.pi
CENTRE = np.array([1.5, 1.5])


def rotation(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def rotation_increment(x, lam_n, lam):
    """Displacement increment of a rigid rotation about CENTRE from theta lam_n to theta lam,
    at the (start-of-step) positions x of the grid vertices."""
    dR = rotation(THETA * lam) @ rotation(THETA * lam_n).T - np.eye(2)
    return (x - CENTRE) @ dR.T


def rotating_block(scheme, planes):
    """A unit block (2 x 2 points per cell, h = 0.25) centred in a 3 x 3 grid, no body force;
    the rotation is prescribed on the vertical grid planes at ``planes`` (within 'box')."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [3.0, 3.0], [12, 12])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([1.0, 1.0], [2.0, 2.0]))
    effects = [gimpx.Dirichlet(0, x, "displacement", components=[0, 1], within=box,
                               increment=rotation_increment) for x, box in planes]
    effects.append(gimpx.FiniteStrain())
    return gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(1e4, 0.3),
                       effects=effects, scheme=scheme, loading=gimpx.Loading(steps=10))


def check_rigid(scene, tol):
    p, E = scene.points, 1e4
    R = rotation(THETA)
    assert np.abs(p.stress).max() < 1e-8 * E
    assert np.abs(p.F[:, :2, :2] - R).max() < tol
    np.testing.assert_allclose(p.x, (p.x0 - CENTRE) @ R.T + CENTRE, rtol=0, atol=tol)
    np.testing.assert_allclose(p.volume, p.volume0, rtol=tol)
    np.testing.assert_allclose(p.half_width, p.half_width0, rtol=tol)  # U = I for cpGIMP


@pytest.mark.parametrize("scheme", ["ugimp", "cpgimp"])
def test_prescribed_rotation_of_the_whole_grid_is_stress_free(scheme):
    """Every grid vertex rotates by 90 degrees in 10 steps: F = R(90), zero stress, positions
    rotated, volumes and domains unchanged (measured errors ~1e-14)."""
    planes = [(0.25 * i, ([0.25 * i, 0.0], [0.25 * i, 3.0])) for i in range(13)]
    scene = rotating_block(scheme, planes)
    scene.run()
    check_rigid(scene, 1e-12)


@pytest.mark.parametrize("scheme", ["ugimp", "cpgimp"])
def test_rotation_prescribed_on_a_line_carries_the_body_rigidly(scheme):
    """Only the middle of the vertical grid line through the centre is driven; the rest of
    the block must follow rigidly (no stress, F = R(90 deg), positions rotated)."""
    scene = rotating_block(scheme, [(1.5, ([1.5, 1.25], [1.5, 1.75]))])
    scene.solver.max_cuts = 0
    scene.run()
    check_rigid(scene, 1e-8)


# -- the cantilever ------------------------------------------------------------------------------
def test_cantilever_against_the_elastica():
    """cpGIMP, 4 cells through the thickness, 2 x 2 points per cell, 20 steps to
    P L^2/EI = 10, with the ghost penalty (gamma = 0.1) on the cut cells of the bent beam
    (about 4 s). Measured errors of the tip deflection against the elastica: k = 0.5:
    dv -0.12 %, dh -1.5 %; k = 1: dv -0.99 %, dh -3.4 %; k = 10: dv +2.36 %, dh +1.82 %
    (8 cells through: +2.31 %, +1.59 %). Without the penalty the same run reaches
    dh +7.3 % at k = 10 and 8 cells through do not converge (weakly supported nodes)."""
    r = run_cantilever(scheme="cpgimp", cells_through=4, points_per_cell=2, steps=20,
                       ghost=0.1)
    assert r["failed_at"] is None, r["message"]
    assert len(r["k"]) == 20 and r["k"][-1] == pytest.approx(10.0)
    dv, dh = np.array(r["dv_error"]), np.array(r["dh_error"])
    assert abs(dv[0]) < 0.005 and abs(dh[0]) < 0.02  # k = 0.5
    assert abs(dv[1]) < 0.015 and abs(dh[1]) < 0.04  # k = 1
    assert abs(dv[-1]) < 0.03 and abs(dh[-1]) < 0.025  # k = 10
    assert np.all(np.diff(r["dv"]) > 0) and np.all(np.diff(r["dh"]) > 0)


def test_cpgimp_domains_may_grow_beyond_half_a_cell():
    """cpGIMP domains stretched past half a cell are neither refused nor split: the closed-form
    weights hold for any domain size and the stencil widens (here to 4 nodes per axis). A
    block (nu = 0) pulled to 2.5 times its length: Cauchy sigma_xx = E ln(lam) / lam at every
    point to 1e-8 E."""
    E = 100.0
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [8.0, 1.0], [8, 1])
    points = gimpx.MaterialPoints.seed(grid, 2, 0.0, box=([0.0, 0.0], [2.0, 1.0]))
    # x = 0 fixed, the grid plane x = 1 inside the block pulled by 1.5: the part between them
    # is stretched to lam = 2.5, the rest follows stress free
    scene = gimpx.Scene(
        grid=grid, points=points, material=gimpx.LinearElastic(E, 0.0), scheme="cpgimp",
        effects=[gimpx.Dirichlet(0, 0.0, "fixed"), gimpx.Dirichlet(1, 0.0, "roller"),
                 gimpx.Dirichlet(1, 1.0, "roller"), gimpx.FiniteStrain(),
                 gimpx.Dirichlet(0, 1.0, "displacement", components=[0], value=1.5)],
        loading=gimpx.Loading(steps=15))
    solver = scene.run()
    stretch = solver.points.F[:, 0, 0]
    assert stretch.max() > 2.0
    sigma = solver.points.stress[:, 0, 0]
    exact = E * np.log(stretch) / stretch
    assert np.abs(sigma - exact).max() < 1e-8 * E
    stencil = gimpx.build_stencil(grid, solver.points, "cpgimp")
    assert stencil.widths[0] >= 4
