"""Local von Mises elasto-plasticity in the solver (seed eqs 15-21), against closed forms.

Homogeneous plane-strain compression (first yield, perfectly plastic limit, hardening slope),
quadratic Newton convergence with the consistent tangent, Prandtl's footing on a coarse grid,
the state arrays and their output, commit-on-convergence, and the grid dependence of local
softening. The scenes are those of the demos (gimpx.problems: compression_block,
strip_footing, local_softening_bar), so the tests check what the documentation shows.
"""

from __future__ import annotations

import numpy as np
import pytest

import gimpx
from gimpx import problems
from gimpx.io import point_arrays, read_vtp_arrays, write_vtp
from gimpx.problems import (
    compression_block,
    hardening_bar,
    local_softening_bar,
    measure_block,
    run_block,
    run_footing,
    run_local_softening_bar,
    strip_footing,
)
from gimpx.solver import Solver, convergence_rate


# -- 1. homogeneous plane-strain compression ---------------------------------------------------
def von_mises(sxx, syy, szz):
    """The von Mises stress of a diagonal stress state, written out by hand."""
    return np.sqrt(0.5 * ((sxx - syy) ** 2 + (syy - szz) ** 2 + (szz - sxx) ** 2))


def plane_strain_hardening_slope(E, nu, H, sigma_y=1.0, strain_over_yield=30.0, steps=3000):
    """d sigma_yy / d eps_yy of the continuum response (an independent reference): von Mises
    with linear hardening, sigma_xx = 0 and eps_zz = 0, integrated by RK4 from first yield with
    the elasto-plastic tangent C - (2G)^2 n (x) n / (2G + 2H/3) (n = s / |s|), to
    ``strain_over_yield`` times the first-yield strain; returns the tangent slope there."""
    G, lam = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
    C = lam * np.ones((3, 3)) + 2 * G * np.eye(3)

    def tangent(sigma):
        s = sigma - sigma.mean()
        n = s / np.linalg.norm(s)
        return C - (2 * G) ** 2 * np.outer(n, n) / (2 * G + 2 * H / 3)

    def rate(sigma):  # d sigma / d eps_yy with d sigma_xx = 0, d eps_zz = 0
        D = tangent(sigma)
        d_exx = -D[0, 1] / D[0, 0]
        return D[:, 0] * d_exx + D[:, 1]

    s_fy = sigma_y / np.sqrt(1 - nu + nu * nu)  # hand: von Mises of (0, s, nu s) = sigma_y
    sigma = np.array([0.0, -s_fy, -nu * s_fy])
    e_fy = (1 - nu * nu) * s_fy / E
    de = -(strain_over_yield - 1.0) * e_fy / steps
    for _ in range(steps):
        k1 = rate(sigma)
        k2 = rate(sigma + 0.5 * de * k1)
        k3 = rate(sigma + 0.5 * de * k2)
        k4 = rate(sigma + de * k3)
        sigma = sigma + de * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    return rate(sigma)[1]


def test_closed_forms_of_the_block():
    """The closed forms against hand computations: the von Mises stress of the elastic state
    (0, sigma_yy, nu sigma_yy) at first yield and of the plastic limit state (0, sigma_yy,
    sigma_yy / 2), where s_zz = 0, is sigma_y; the hardening-slope limits."""
    for nu in (0.0, 0.3, 0.49):
        s = problems.first_yield_stress(2.0, nu)
        assert von_mises(0.0, -s, -nu * s) == pytest.approx(2.0, rel=1e-14)
    s = problems.limit_stress(2.0)
    assert von_mises(0.0, -s, -0.5 * s) == pytest.approx(2.0, rel=1e-14)
    assert problems.first_yield_displacement(1e8, 0.3, 1.0, 2.0) == pytest.approx(
        2.0 * (1 - 0.09) / np.sqrt(0.79) / 1e8, rel=1e-14)
    E, nu = 1e8, 0.3
    assert problems.hardening_slope(E, nu, 1e20 * E) == pytest.approx(E / (1 - nu**2), rel=1e-9)
    assert problems.hardening_slope(E, nu, 1e-9 * E) == pytest.approx(4e-9 * E / 3, rel=1e-6)


@pytest.mark.parametrize("scheme", ["mpm", "ugimp"])
def test_block_first_yield_and_perfectly_plastic_limit(scheme):
    """First yield at sigma_y / sqrt(1 - nu + nu^2) and the limit 2 sigma_y / sqrt 3, from the
    platen reaction / W and from the particles, to 1e-6 (sigma_y / E = 1e-8; measured: 3e-9
    and 7e-9 for the reaction (the det F of the volume update), < 1e-11 for the particles)."""
    problem = compression_block(scheme)
    _, rows = run_block(problem)
    m = measure_block(problem, rows)
    elastic, plastic = m["first_yield_bracket"]
    assert elastic == 0.0 and plastic > 0.0  # first yield between (1 -+ 1e-7) delta_y
    assert abs(m["first_yield_reaction_error"]) < 1e-6
    assert abs(m["first_yield_particle_error"]) < 1e-6
    assert abs(m["first_yield_displacement_error"]) < 1e-6
    assert m["limit_factor"] == 40.0
    assert abs(m["limit_reaction_error"]) < 1e-6
    assert abs(m["limit_particle_error"]) < 1e-6
    assert m["limit_sxx_max"] < 1e-5  # lateral side free: sigma_xx = 0
    # MPM keeps the solution homogeneous exactly (measured spread 3e-11); uGIMP domains do not
    # follow the compression and overlap by the strain (measured 2.2e-6 at 40 delta_y)
    assert m["limit_particle_spread"] < (1e-9 if scheme == "mpm" else 5e-6)
    # before the limit the stress is still measurably below it: the check can fail
    assert rows["syy_mean"][4] < (1 - 1e-3) * problems.limit_stress(1.0)  # 2 delta_y


def test_block_hardening_slope_matches_the_ray():
    """H = E/10: the slope of the plane-strain plastic branch tends to the closed-form ray
    (measured: 1e-11 (particles), 5e-8 (reaction) after 30 delta_y); the ray itself is the
    slope of the continuum response integrated independently to 30 delta_y (measured
    agreement 3e-14; at 3 delta_y it is still 0.7 % off)."""
    E, nu, H = 1e8, 0.3, 1e7
    problem = compression_block("mpm", E=E, nu=nu, hardening=H, factors=np.arange(1.0, 31.0))
    _, rows = run_block(problem)
    d = np.array(rows["factor"]) * problem.parameters["delta_y"]
    exact = problems.hardening_slope(E, nu, H)
    slope = np.diff(rows["syy_mean"]) / np.diff(d)
    slope_r = np.diff(rows["reaction_stress"]) / np.diff(d)
    assert abs(slope[-1] / exact - 1) < 1e-6
    assert abs(slope_r[-1] / exact - 1) < 1e-6
    assert abs(slope[0] / exact - 1) > 1e-2  # the transient: not the ray at first yield
    # the closed-form ray is the slope of the continuum response (integrated by hand, RK4)
    assert exact == pytest.approx(plane_strain_hardening_slope(E, nu, H), rel=1e-12)


def test_bar_hardening_slope_is_eh_over_e_plus_h():
    """1D uniaxial stress: plastic slope E H / (E + H) from first yield (measured 1.6e-7, the
    volume update at strain 4e-8)."""
    E, H = 1e8, 1e7
    solver = hardening_bar(E=E, hardening=H).run()
    force = np.array([rec.reactions["end"][0] for rec in solver.history])
    u = np.array([0.5, 1.0, 2.0, 3.0, 4.0]) / E
    assert force[0] == pytest.approx(0.5, rel=1e-9)  # elastic
    slope = np.diff(force[1:]) / np.diff(u[1:])
    assert np.all(np.abs(slope / problems.uniaxial_hardening_slope(E, H) - 1) < 1e-6)


# -- 2. Newton -------------------------------------------------------------------------------
def test_newton_is_quadratic_on_plastic_steps():
    """Consistent tangent: observed order >= 1.8 over the last three residuals of plastic
    steps (the first entry of a step, the imbalance before the prescribed increment is
    applied, is left out). Measured: block (MPM and uGIMP) 2.0; footing, plastic zone
    growing, first three steps 2.02, 1.95, 1.86."""
    for scheme in ("mpm", "ugimp"):
        _, rows = run_block(compression_block(scheme, factors=(0.5, 1.5, 2.0, 3.0, 4.0)))
        for residuals in rows["residuals"][1:]:
            assert len(residuals) >= 4
            assert convergence_rate(residuals[1:]) >= 1.8, residuals
    scene = strip_footing(2, 1, steps=10).scene
    scene.validate()
    solver = Solver(scene)
    for k, lam in enumerate(scene.loading.factors()[:3], start=1):
        record = solver.advance(float(lam), k)
        assert record.cuts == 0
        assert np.count_nonzero(solver.points.state["eq_plastic_strain"]) > 0
        assert convergence_rate(record.residuals[1:]) >= 1.8, record.residuals


# -- 3. Prandtl's footing ----------------------------------------------------------------------
def test_coarse_footing_limit_pressure():
    """Smooth footing, uGIMP with 1 point per cell, h = B/4, against Prandtl's (2 + pi) c_u:
    measured peak q = 5.640 c_u, +9.69 %; asserted above the closed form (the discrete
    mechanism is stiffer, as on every grid measured) and below +10 %."""
    _, rows = run_footing(strip_footing(2, 1))
    assert rows["failure"] is None
    assert 0.0 < rows["error"] < 0.10, rows["peak"]
    q = np.array(rows["q"])
    assert np.all(np.abs(np.diff(q[-10:])) < 0.01 * rows["peak"])  # a plateau, not a rise


def test_footing_error_falls_under_refinement():
    """The reduced form of the h = B/16 result of demos/strip_footing.py (+1.3 %, stored in
    docs/results/strip_footing.json): h = B/8, 16 steps to settlement 0.004 B, against
    Prandtl's (2 + pi) c_u: measured +3.69 % (1 s); asserted in (0, +3.8 %) and below the
    h = B/4 error."""
    _, coarse = run_footing(strip_footing(2, 1))
    _, rows = run_footing(strip_footing(4, 1, settlement=0.004, steps=16))
    assert rows["failure"] is None
    assert 0.0 < rows["error"] < 0.038, rows["peak"]
    assert rows["error"] < 0.5 * coarse["error"]


@pytest.mark.slow
def test_footing_fine_grid_and_locking():
    """h = B/16: +1.31 % (measured, docs/results/strip_footing.json); with 2x2 points per cell
    the grid of the coarse test locks: +52 % at settlement 0.006 B."""
    _, rows = run_footing(strip_footing(8, 1))
    assert 0.0 < rows["error"] < 0.014, rows["peak"]
    _, rows = run_footing(strip_footing(2, 2))
    assert rows["error"] > 0.4, rows["peak"]


def test_two_points_per_cell_lock():
    """MPM 2x2 (a 2x2 quadrature of Q1), h = B/4: +52 % and still rising (measured)."""
    _, rows = run_footing(strip_footing(2, 2, "mpm"))
    assert rows["error"] > 0.4
    assert rows["q"][-1] > rows["q"][-2]


# -- 4. state arrays and their output ----------------------------------------------------------
def test_state_arrays_and_their_output(tmp_path):
    """plastic_strain (N, 3, 3) traceless and symmetric, eq_plastic_strain (N,), sigma_y0 (N,);
    point_arrays exports them (9 and 1 components) and a VTP file keeps them."""
    problem = compression_block("mpm", factors=(0.5, 2.0, 8.0))
    solver, _ = run_block(problem)
    state = solver.points.state
    n = solver.points.count
    assert state["plastic_strain"].shape == (n, 3, 3)
    assert state["eq_plastic_strain"].shape == (n,)
    assert state["sigma_y0"].shape == (n,)
    ep = state["plastic_strain"]
    assert np.abs(np.trace(ep, axis1=1, axis2=2)).max() < 1e-12 * np.abs(ep).max()
    assert np.allclose(ep, ep.transpose(0, 2, 1), atol=0.0)
    # the flow direction turns as sigma_zz moves to the mean, so eps_bar_p >= sqrt(2/3)|eps_p|
    norm = np.sqrt(2.0 / 3.0) * np.sqrt(np.einsum("pij,pij->p", ep, ep))
    assert np.all(state["eq_plastic_strain"] >= norm * (1 - 1e-12))
    assert np.all(state["eq_plastic_strain"] > 0.0)
    # total = elastic + plastic (eq 18): sigma from the elastic strain (eq 19)
    m = problem.scene.material
    response = m.update_elastic(solver.points.strain - ep, state, 2)
    assert np.allclose(response.stress, solver.points.stress, rtol=0, atol=1e-12)

    arrays = point_arrays(solver.points)
    assert arrays["plastic_strain"].shape == (n, 9)
    assert np.array_equal(arrays["plastic_strain"], ep.reshape(n, 9))
    assert np.array_equal(arrays["eq_plastic_strain"], state["eq_plastic_strain"])
    assert np.array_equal(arrays["sigma_y0"], state["sigma_y0"])
    write_vtp(tmp_path / "p.vtp", solver.points.x, arrays)
    back = read_vtp_arrays(tmp_path / "p.vtp")
    assert np.array_equal(back["eq_plastic_strain"], state["eq_plastic_strain"])
    assert np.array_equal(back["plastic_strain"].reshape(n, 9), ep.reshape(n, 9))


def test_uniaxial_plastic_strain_components():
    """1D: eps_p = diag(a, -a/2, -a/2) and eq_plastic_strain = a = sqrt(2/3)|eps_p|."""
    solver = hardening_bar().run()
    ep = solver.points.state["plastic_strain"]
    a = solver.points.state["eq_plastic_strain"]
    assert np.all(a > 0)
    assert np.allclose(ep[:, 0, 0], a, rtol=1e-14)
    assert np.allclose(ep[:, 1, 1], -0.5 * a, rtol=1e-14)
    assert np.allclose(np.sqrt(2 / 3) * np.linalg.norm(ep.reshape(-1, 9), axis=1), a)


# -- 5. commit only on convergence -------------------------------------------------------------
def test_failed_plastic_step_leaves_the_points_untouched():
    """max_iterations = 1, max_cuts = 0 on a plastic step: ConvergenceError, and the state,
    stress, strain, positions and load factor are those of the last converged step; with the
    settings restored the same step then gives the result of an uninterrupted run."""
    scene = compression_block("ugimp", factors=(0.5, 2.0, 4.0)).scene
    scene.validate()
    solver = Solver(scene)
    solver.advance(0.5, 1)
    solver.advance(2.0, 2)
    before = solver.points.copy()
    assert np.count_nonzero(before.state["eq_plastic_strain"]) == before.count
    solver.settings.max_iterations, solver.settings.max_cuts = 1, 0
    with pytest.raises(gimpx.ConvergenceError, match="did not converge"):
        solver.advance(4.0, 3)
    p = solver.points
    for key, value in before.state.items():
        assert np.array_equal(p.state[key], value), key
    for name in ("x", "stress", "strain", "F", "volume", "half_width"):
        assert np.array_equal(getattr(p, name), getattr(before, name)), name
    assert solver.load_factor == 2.0
    assert len(solver.history) == 2

    solver.settings.max_iterations, solver.settings.max_cuts = 25, 6
    solver.advance(4.0, 3)
    reference, _ = run_block(compression_block("ugimp", factors=(0.5, 2.0, 4.0)))
    # same result up to the round-off of the linear solver (threaded factorisations)
    assert np.allclose(p.state["eq_plastic_strain"], reference.points.state["eq_plastic_strain"],
                       rtol=1e-9, atol=0.0)
    assert np.allclose(p.stress, reference.points.stress, rtol=0.0, atol=1e-9)


# -- 6. local softening depends on the grid ----------------------------------------------------
def test_local_softening_depends_on_the_grid():
    """Weak central cell, H = -E/40: post-peak slope 1/(L/E + h/H) and dissipated energy
    h (sigma_p^2 - sigma_e^2) / (2|H|), both set by the cell size. Measured (9 / 33 cells):
    slopes -0.290 E / -4.68 E (closed form -0.290 E / -4.71 E), energies 3.59e-4 / 9.80e-5."""
    out = {}
    for cells in (9, 33):
        problem = local_softening_bar(cells)
        _, rows = run_local_softening_bar(problem)
        assert rows["failure"] is None
        assert rows["peak"] == pytest.approx(0.9 * problem.parameters["sigma_y"], rel=1e-3)
        assert rows["plastic_points"] == 2  # the two points of the central cell
        assert rows["slope"] == pytest.approx(problem.parameters["slope"], rel=0.02)
        assert rows["dissipated"] == pytest.approx(rows["dissipated_exact"], rel=0.01)
        out[cells] = rows
    # grid dependence: the slope steepens 16-fold, the energy falls with h
    assert out[33]["slope"] / out[9]["slope"] > 10.0
    assert out[9]["dissipated"] / out[33]["dissipated"] == pytest.approx(33 / 9, rel=0.02)


def test_local_softening_snaps_back_on_a_fine_grid():
    """h = L/65 < L |H| / E: the branch snaps back and displacement control stops at the
    peak (the run catches the ConvergenceError)."""
    problem = local_softening_bar(65)
    assert problem.parameters["slope"] > 0.0
    _, rows = run_local_softening_bar(problem)
    assert rows["failure"] is not None
    assert max(rows["u"]) <= problem.parameters["u_peak"] * (1 + 1e-9)
