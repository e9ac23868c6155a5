"""A 2D shear band with gradient plasticity (seed sec. 3.2) against local plasticity: Newton
order of the coupled system on softening steps, where the plastic zone starts, the sign of the
plastic multiplier, and (slow) the band width under refinement. Scenes and band measurement
come from :func:`gimpx.problems.shear_band_block` (the scene of ``demos/shear_band.py``)."""

import runpy
from pathlib import Path

import numpy as np
import pytest

from gimpx.gradient import UNLOADING
from gimpx.problems import (
    SHEAR_BAND_DISPLACEMENTS,
    SHEAR_BAND_GRIDS,
    SHEAR_BAND_TOP,
    SHEAR_BAND_WIDTH,
    band_geometry,
    shear_band_block,
)
from gimpx.solver import Solver, convergence_rate

CELLS = 10  # the demo's coarsest grid: 10 x 20 cells, 1800 points; the imperfection is a cell
STEPS = 11  # the demo's first 11 steps, to a top displacement of 3.0e-3
#: the band width of the gradient model here: 6 cells, as w = 0.3 on the demo's 20 x 40 grid
#: (with w / h = 3 the band-forming step does not converge: docs/gradient_plasticity.md)
WIDTH = 2 * SHEAR_BAND_WIDTH


def run_coarse(gradient: bool):
    """The demo's block and loading on the coarse grid."""
    scene = shear_band_block(CELLS, gradient=gradient, width=WIDTH,
                             displacements=SHEAR_BAND_DISPLACEMENTS[:STEPS]).scene
    scene.validate()
    solver = Solver(scene)
    weak = solver.points.state["sigma_y0"] < 1.0
    kappas, forces = [], []
    for k, lam in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(float(lam), k)
        kappas.append(solver.points.state["eq_plastic_strain"].copy())
        forces.append(-record.reactions[SHEAR_BAND_TOP][1])
    return solver, weak, kappas, np.array(forces)


def newton_passes(residuals: list[float], rtol: float) -> list[list[float]]:
    """The residuals of a step split into Newton passes: a pass ends where the residual is
    below rtol; the next one starts when unloading points left the plastic set."""
    passes, current = [], []
    for r in residuals[1:]:  # residuals[0] is the start of the step
        current.append(r)
        if r <= rtol:
            passes.append(current)
            current = []
    return passes + ([current] if current else [])


@pytest.fixture(scope="module")
def gradient_run():
    return run_coarse(gradient=True)


@pytest.fixture(scope="module")
def local_run():
    return run_coarse(gradient=False)


def test_coupled_newton_converges_at_second_order_on_softening_steps(gradient_run):
    """Past the peak the monolithic [u, kappa] Newton converges at second order: the observed
    order of the last three residuals above round-off of each Newton pass with a fixed plastic
    set (measured on the first pass of the 7 softening steps: 1.80 to 2.05 and one 22.6, median
    2.01). After points unload (they leave the set and Newton goes on) a pass starts from a
    residual of ~1e-3 and its last three residuals give 1.61 to 1.73: reported, checked
    >= 1.3."""
    solver, _, kappas, forces = gradient_run
    peak = int(np.argmax(forces))
    assert peak <= STEPS - 5 and forces[-1] < 0.97 * forces[peak]  # softening (measured -4.7 %)
    first, last = [], []
    for record, kappa in zip(solver.history[peak + 1:], kappas[peak + 1:], strict=True):
        assert np.any(kappa != 0.0)
        passes = newton_passes(record.residuals, solver.settings.rtol)
        first.append(convergence_rate(passes[0]))
        if len(passes) > 1 and sum(r > 1e-13 for r in passes[-1][1:]) >= 3:
            last.append(convergence_rate(passes[-1][1:]))  # from its second residual
    assert len(first) >= 5
    assert np.median(first) >= 1.9, first
    assert min(first) >= 1.7, first
    assert all(r >= 1.3 for r in last), last


@pytest.mark.parametrize("model", ["gradient", "local"])
def test_plastic_zone_starts_at_the_imperfection(model, gradient_run, local_run):
    _, weak, kappas, _ = gradient_run if model == "gradient" else local_run
    first = next(k for k in kappas if np.any(k != 0.0))
    assert np.all(weak[first != 0.0])
    assert np.count_nonzero(first) >= 4


def test_local_band_is_at_45_degrees_from_the_imperfection(local_run):
    """The band runs from the imperfection at about 45 degrees (measured 43.1 on this grid)."""
    solver, _, kappas, _ = local_run
    band = band_geometry(solver.points.x, kappas[-1])
    assert band["rows"] >= 5
    assert abs(band["angle"] - 45.0) < 6.0, band
    assert abs(band["intercept"]) < 0.15, band  # the centre line passes near the corner


def test_gradient_band_width_against_two_pi_l_on_the_coarse_grid(gradient_run):
    """The reduced form of the demo's band width (docs/results/shear_band.json): the gradient
    band of the coarse run (w = 2 pi l = 0.6 = 6 cells, 11 steps), 2 x FWHM normal to the band,
    against the closed-form width 2 pi l of the 1D argument. Measured 0.794 = 1.32 w: wider
    than w, as on every grid, and nearer w as w / h grows (1.27 w at w / h = 6 with 16 steps,
    1.013 w at w / h = 15); asserted in (w, 1.33 w), the band measured on at least 5 rows."""
    solver, _, kappas, _ = gradient_run
    band = band_geometry(solver.points.x, kappas[-1])
    assert band["rows"] >= 5, band
    assert 1.0 < band["width_half"] / WIDTH < 1.33, band


def test_gradient_multiplier_satisfies_kuhn_tucker(gradient_run):
    """kappa never decreases (eq 21, Delta kappa >= 0) beyond the solver's tolerance: plastic
    points whose multiplier goes negative unload, but a point stays plastic while its increment
    is above -UNLOADING times the step's largest one (gimpx.gradient.UNLOADING), so a point at
    kappa = 0 could end slightly below (measured: none below 0, the largest kappa 4.7e-3)."""
    _, _, kappas, _ = gradient_run
    zero = np.zeros_like(kappas[0])
    for before, after in zip([zero] + kappas[:-1], kappas, strict=True):
        step_max = max(float((after - before).max()), 0.0)
        assert np.all(after - before >= -UNLOADING * step_max - 1e-14)
    assert kappas[-1].min() >= -UNLOADING * kappas[-1].max()


@pytest.mark.slow
def test_band_width_under_refinement(tmp_path):
    """The demo on 10 x 20 to 40 x 80 cells (6 minutes on 2 shared cores; its stored run is
    docs/results/shear_band.json). Measured
    widths (2 x FWHM normal to the band): gradient 0.381, 0.335, 0.311 on 20 x 40, 30 x 60,
    40 x 80 (2 pi l = 0.3; on 10 x 20, w / h = 3, the band-forming step 4 does not converge),
    local 0.655, 0.321, 0.213, 0.187 (6.4 to 7.5 h); angles 42.4-43.1 degrees; end force of the
    gradient model 0.857, 0.813, 0.795, of the local one 0.982, 0.764, 0.498, 0.403."""
    demo = runpy.run_path(str(Path(__file__).resolve().parents[1] / "demos" / "shear_band.py"))
    results = demo["main"](out=tmp_path, screenshot=False)
    grids = SHEAR_BAND_GRIDS
    g = results["gradient"]["width_half_by_grid"]
    loc = results["local"]["width_half_by_grid"]
    for model, on in (("gradient", grids[1:]), ("local", grids)):
        for cells in on:
            band = results[model][str(cells)]["band"]
            assert results[model][str(cells)]["failure"] is None, (model, cells)
            assert abs(band["angle"] - 45.0) < 6.0, (model, cells, band)
            assert abs(band["intercept"]) < 0.1, (model, cells, band)  # from the imperfection
    # the local band narrows in proportion to h
    assert loc[0] / loc[-1] > 0.6 * grids[-1] / grids[0]
    # the gradient band tends to 2 pi l from above and is the wider one on the finer grids
    assert g[1] > g[2] > g[3] > SHEAR_BAND_WIDTH
    assert g[3] / SHEAR_BAND_WIDTH - 1.0 < 0.08
    assert all(g[k] > loc[k] for k in (1, 2, 3))
    # load-displacement: the gradient curves approach each other (differences 0.044, 0.018),
    # the local ones do not (0.218, 0.266 on the three coarse grids; then 0.095, with the
    # local band's core far past the yield-stress floor at kappa = 0.02: kappa up to 0.042)
    fg, fl = ([results[m][str(n)]["force"][-1] for n in grids] for m in ("gradient", "local"))
    assert abs(fg[3] - fg[2]) < 0.6 * abs(fg[2] - fg[1])
    assert abs(fl[2] - fl[1]) > abs(fl[1] - fl[0])
