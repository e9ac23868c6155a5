"""A 2D shear band with gradient plasticity (micromorphic form) against local plasticity, far
past the peak with moving points and finite strain: the Kuhn-Tucker conditions at every
point of every step (recomputed here from the points, and against the term's report), the
Newton order on softening steps, the peak between first yield and the plastic limit, the
band's angle and width, the body spreading into the empty cells. Reduced versions of
``demos/shear_band.py`` on its coarsest grid, with the scene of
:func:`gimpx.problems.shear_band_block` and :data:`gimpx.problems.SHEAR_BAND_LARGE`."""

import runpy
from pathlib import Path

import numpy as np
import pytest

from gimpx.gradient import MODULUS_FACTOR, GradientPlasticity
from gimpx.problems import (
    SHEAR_BAND_LARGE,
    SHEAR_BAND_ROWS,
    SHEAR_BAND_TOP,
    SHEAR_BAND_WIDTH,
    band_geometry,
    first_yield_stress,
    limit_stress,
    shear_band_block,
    shear_band_displacements,
)
from gimpx.solver import Solver, convergence_rate

CELLS = 10  # the demo's coarsest grid: 10 x 20 cells, 1800 points
#: the demo's band width w = 2a = 0.3: 3 cells here (with w = 0.6 the band covers most of a
#: row, and its half maximum is not reached on both sides)
WIDTH = SHEAR_BAND_WIDTH
END = 9.8e-3  # the demo's comparison displacement: 13 steps, 7 of 1e-3 past the peak
H = SHEAR_BAND_LARGE["hardening"]
RESIDUAL = SHEAR_BAND_LARGE["residual_yield"]
#: the mirror image of the demo's lower rows: where the band runs (from the top corner)
UPPER_ROWS = (2.0 - SHEAR_BAND_ROWS[1], 2.0 - SHEAR_BAND_ROWS[0])


def yield_function(points, chi: float | None) -> np.ndarray:
    """f = sigma_eq(tau) - max(sigma_y0 + H kappa, residual) - chi (kappa - kappa_bar) at the
    points, written out here (Kirchhoff tau = det(F) sigma; von Mises sqrt(3/2 s:s))."""
    tau = np.linalg.det(points.F)[:, None, None] * points.stress
    s = tau - np.trace(tau, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3.0
    sigma_eq = np.sqrt(1.5 * np.einsum("pij,pij->p", s, s))
    kappa = points.state["eq_plastic_strain"]
    f = sigma_eq - np.maximum(points.state["sigma_y0"] + H * kappa, RESIDUAL)
    if chi is not None:
        f -= chi * (kappa - points.state["kappa_nonlocal"])
    return f


def run_coarse(gradient: bool):
    """The demo's block and loading on the coarse grid, to END; per step the force, kappa,
    f at the points and the term's report."""
    problem = shear_band_block(CELLS, gradient=gradient, width=WIDTH,
                               displacements=shear_band_displacements(END), **SHEAR_BAND_LARGE)
    scene = problem.scene
    scene.validate()
    solver = Solver(scene)
    chi = MODULUS_FACTOR * -H if gradient else None
    steps = []
    for k, lam in enumerate(scene.loading.factors(), start=1):
        before = solver.points.state["eq_plastic_strain"].copy()
        record = solver.advance(float(lam), k)
        p = solver.points
        steps.append({"force": -record.reactions[SHEAR_BAND_TOP][1], "before": before,
                      "kappa": p.state["eq_plastic_strain"].copy(),
                      "f": yield_function(p, chi), "record": record})
    return solver, steps


@pytest.fixture(scope="module")
def gradient_run():
    return run_coarse(gradient=True)


@pytest.fixture(scope="module")
def local_run():
    return run_coarse(gradient=False)


@pytest.mark.parametrize("model", ["gradient", "local"])
def test_kuhn_tucker_at_every_point_of_every_step(model, gradient_run, local_run):
    """Delta kappa >= 0 at every point (to round-off), f <= 0 everywhere and f = 0 where kappa
    grew, with f written out from the points' stress and state: the return map at every
    point, also with the gradient term, at finite strain and with moving points. (A step
    that was cut is several increments: a point may flow in one and unload in the next, so
    f = 0 is checked on the uncut steps.)"""
    _, steps = gradient_run if model == "gradient" else local_run
    checked = 0
    for step in steps:
        increment = step["kappa"] - step["before"]
        flowed = increment > 0.0
        assert increment.min() >= -1e-15
        assert step["f"].max() <= 1e-9
        if step["record"].cuts == 0 and flowed.any():
            assert np.abs(step["f"][flowed]).max() <= 1e-9
            checked += 1
    assert checked >= len(steps) - 3  # every plastic step but the cut ones


def test_the_kuhn_tucker_report_is_what_the_points_show(gradient_run):
    """Each step's report (record.terms, also in summary.json) against f and Delta kappa of
    the points recomputed here."""
    _, steps = gradient_run
    for step in [s for s in steps if s["record"].cuts == 0]:  # the report is the last cut's
        report = step["record"].terms["gradient_plasticity"]
        increment = step["kappa"] - step["before"]
        flowed = increment > 0.0
        assert report["plastic_points"] == np.count_nonzero(flowed)
        assert report["min_increment"] == pytest.approx(min(increment.min(), 0.0), abs=1e-15)
        assert report["max_consistency"] == pytest.approx(
            np.abs(step["f"][flowed]).max(initial=0.0), abs=1e-12)
        if (~flowed).any():
            assert report["max_yield_elastic"] == pytest.approx(step["f"][~flowed].max(),
                                                                abs=1e-12)
        assert 0.0 <= report["balance"] <= 1e-9  # the solver's rtol


def test_peak_between_first_yield_and_the_plastic_limit_then_softening(gradient_run, local_run):
    """The platen force / W peaks between the plane-strain first-yield stress of the weak
    square, 0.9 / sqrt(1 - nu + nu^2), and the perfectly plastic limit 2 sigma_y / sqrt(3)
    of the sound block, then falls (softening)."""
    for _, steps in (gradient_run, local_run):
        forces = np.array([s["force"] for s in steps])
        peak = int(np.argmax(forces))
        assert first_yield_stress(0.9, 0.3) < forces[peak] < limit_stress(1.0)
        assert peak < len(forces) - 5
        assert forces[-1] < 0.85 * forces[peak]
        assert np.all(np.diff(forces[peak + 1:]) < 0.0)


def test_coupled_newton_converges_at_second_order_on_softening_steps(gradient_run):
    """Past the peak the monolithic [u, kappa_bar] Newton with the exact coupled tangent
    converges at second order: the observed order of the last three residuals above
    round-off of each softening step (measured: median above 3, one step 0.97)."""
    solver, steps = gradient_run
    forces = np.array([s["force"] for s in steps])
    peak = int(np.argmax(forces))
    rates = []
    for record in solver.history[peak + 1:]:
        residuals = [r for r in record.residuals if r > 1e-13]
        if len(residuals) >= 3:
            rates.append(convergence_rate(residuals))
    assert len(rates) >= 5
    assert np.median(rates) >= 1.8, rates
    assert np.mean(np.array(rates) >= 1.5) >= 0.8, rates


@pytest.mark.parametrize("model, rows, angle, top", [("gradient", 3, 16.0, 0.4),
                                                     ("local", 5, 6.0, 0.15)])
def test_band_at_45_degrees_from_the_top_corner(model, rows, angle, top, gradient_run,
                                                local_run):
    """The band runs at about 45 degrees down from the top corner at the symmetry plane (the
    mirror image of the weak one: with moving points the platen, a grid plane, is left by the
    material, which weakens the top corner more than the weak square does). The gradient band
    is 3 cells wide here and measured on 3 rows only (angle 149.7 degrees, centre line at
    x = -0.34 at y = 2); the demo measures it on finer grids."""
    solver, steps = gradient_run if model == "gradient" else local_run
    band = band_geometry(solver.points.x0, steps[-1]["kappa"], UPPER_ROWS)
    assert band["rows"] >= rows, band
    assert abs(band["angle"] - 135.0) < angle, band
    assert abs(band["intercept"] + 2.0 * band["slope"]) < top, band  # x at y = 2


def test_gradient_band_is_wider_than_the_1d_zone_at_3_cells_per_w(gradient_run):
    """2 x FWHM of the band normal to it against that of the 1D zone of linear softening,
    4 arccos((1 - |cos theta|) / 2) / k (GradientPlasticity.zone): 0.329 for w = 0.3. With 3
    cells per w the band is resolved over a few cells: 0.719 measured (2.19 times), between
    the closed form and 2.3 times it."""
    solver, steps = gradient_run
    term = GradientPlasticity.from_band_width(WIDTH, H)
    k, theta = GradientPlasticity.zone(term.c, H, MODULUS_FACTOR * -H)
    exact = 4.0 * np.arccos((1.0 - abs(np.cos(theta))) / 2.0) / k
    band = band_geometry(solver.points.x0, steps[-1]["kappa"], UPPER_ROWS)
    assert 1.0 < band["width_half"] / exact < 2.3, (band, exact)


def test_the_points_moved_with_the_body(gradient_run):
    """Moving points: the top row of points follows the platen (its displacement END, to
    5.3 % of it measured: the points sit h / 6 below the platen's grid plane and take the
    interpolated displacement) and the free side x = 1 moves out into the empty cells."""
    solver, _ = gradient_run
    p = solver.points
    top = p.x0[:, 1] == p.x0[:, 1].max()
    assert np.abs(p.x[top, 1] - p.x0[top, 1] + END).max() < 0.06 * END
    side = p.x0[:, 0] == p.x0[:, 0].max()
    assert (p.x[side, 0] - p.x0[side, 0]).max() > 0.0


@pytest.mark.slow
def test_band_width_under_refinement(tmp_path):
    """The demo on 10 x 20 and 20 x 40 cells to its comparison displacement: the gradient
    band's width approaches the 1D closed form, the local one narrows with h (measured in the
    stored run at that displacement: gradient 0.719, 0.501 against 0.329, local 0.848,
    0.385; the local band of 20 x 40 starts at the weak corner, at 42 degrees)."""
    demo = runpy.run_path(str(Path(__file__).resolve().parents[1] / "demos" / "shear_band.py"))
    results = demo["main"](out=tmp_path, screenshot=False, grids=(10, 20),
                           end=demo["COMPARE_AT"])
    exact = results["width_half_exact"]
    g = results["gradient"]["width_half_by_grid"]
    loc = results["local"]["width_half_by_grid"]
    for model in ("gradient", "local"):
        for cells in (10, 20):
            entry = results[model][str(cells)]
            assert entry["failure"] is None, (model, cells)
            angle = entry["band"]["angle"]  # from the top corner (about 135) or the weak one
            assert 30.0 < angle < 60.0 or 120.0 < angle < 152.0, (model, cells, entry["band"])
    assert abs(g[1] / exact - 1.0) < abs(g[0] / exact - 1.0)
    assert loc[1] < 0.8 * loc[0]
