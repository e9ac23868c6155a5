"""Plane-strain compression at finite strain far past the peak, reduced from
demos/compression_band.py: the regularised band with moving points, a platen of particles
and adaptive sub-steps."""

import numpy as np
import pytest

from gimpx import problems
from gimpx.solver import Solver


def test_band_to_ten_percent_axial_strain_with_a_following_platen():
    """6 cells across (3 x 3 points per cell), pushed to 10 % axial strain in 10 output
    steps, each sub-stepped adaptively: the run gets there; the force falls from its peak
    to below 0.5 of it (the band at the residual strength; measured 0.41); at every point
    of every step f <= 0 where it did not flow, no kappa decreases and f = 0 to round-off
    where it flowed, at the floored points too (gimpx.gradient.KuhnTucker.floored_points,
    where the micro-force exceeds the strength above the residual one); the sub-steps past
    the peak take a median of at most 8 Newton iterations."""
    displacements = [0.002] + list(np.linspace(0.002, 0.2, 11)[1:])
    problem = problems.shear_band_block(
        6, gradient=True, width=0.6, hardening=-20.0, displacements=displacements,
        empty_cells=5, residual_yield=0.3, move_points=True, finite_strain=True,
        following_platen=True)
    scene = problem.scene
    scene.solver.adaptive = True
    scene.solver.max_cuts = 8
    scene.solver.line_search = 8
    solver = Solver(scene)
    force, past_peak = [], []
    for k, factor in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(factor, k)
        force.append(-record.reactions[problems.SHEAR_BAND_TOP][1])
        if force[-1] < max(force):
            past_peak += record.substeps
        kt = record.terms["gradient_plasticity"]
        assert kt["max_yield_elastic"] <= 1e-9
        assert kt["min_increment"] >= 0.0
        assert kt["max_consistency"] <= 1e-9
    solver.close()
    assert solver.load_factor == 1.0
    assert force[-1] < 0.5 * max(force)
    assert len(past_peak) >= 10 and np.median(past_peak) <= 8


def test_band_by_area_measures_a_straight_band():
    """A band of a cosine profile of support width 0.4 at 50 degrees through the unit square
    sampled on a fine lattice of points: its half-maximum region is 0.2 wide (within 3 %,
    measured 0.6 %), the angle 50 degrees (within 1.5, measured 0.9: the edges cut the band
    obliquely) and its length that of the chord through the square (within 3 %, measured
    0.6 %)."""
    n = 400
    s = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(s, s, indexing="ij"), axis=-1).reshape(-1, 2)
    volume = np.full(x.shape[0], 1.0 / n**2)
    angle = np.radians(50.0)
    normal = np.array([-np.sin(angle), np.cos(angle)])
    d = (x - 0.5) @ normal
    kappa = np.where(np.abs(d) < 0.2, 1.0 + np.cos(np.pi * d / 0.2), 0.0)
    band = problems.band_by_area(x, volume, kappa)
    assert band["angle"] == pytest.approx(50.0, abs=1.5)
    assert band["width"] == pytest.approx(0.2, rel=0.03)
    chord = 1.0 / np.sin(angle)  # from y = 0 to y = 1 through the centre
    assert band["length"] == pytest.approx(chord, rel=0.03)


def test_the_observed_order_skips_the_round_off_floor_and_set_changes():
    """demos/compression_band.py's Newton order: on the merits 1e-1, 1e-2, 1e-4, 1e-8,
    1e-12 (order 2) with a floor of 1e-12 the last triple clear of 100 x the floor is
    (1e-2, 1e-4, 1e-8): p = 2; a point changing its status at the last of them voids the
    pass; a pass converging at the floor (1e-8 then 2e-12) does not count its last merit;
    the run's floor is the median of the passes' last merits."""
    from demos import compression_band as demo

    merit = [1.0, 1e-1, 1e-2, 1e-4, 1e-8, 1e-12]
    assert demo.observed_order(merit, [0] * 6, 1e-12) == pytest.approx(2.0)
    assert np.isnan(demo.observed_order(merit, [0, 5, 3, 0, 1, 0], 1e-12))
    assert np.isnan(demo.observed_order(merit, None, 1e-12))
    floored = [1.0, 1e-2, 1e-4, 1e-8, 2e-12]
    assert demo.observed_order(floored, [0] * 5, 2e-12) == pytest.approx(2.0)
    assert np.isnan(demo.observed_order([1.0, 1e-9, 1e-10, 2e-12], [0] * 4, 2e-12))
    floor, orders = demo.newton_orders([{"merit": merit, "changes": [0] * 6},
                                        {"merit": floored, "changes": [0] * 5},
                                        {"merit": [1.0, 3e-12], "changes": [0, 0]}])
    assert floor == pytest.approx(2e-12)
    assert orders[0] == pytest.approx(2.0) and orders[1] == pytest.approx(2.0)
    assert np.isnan(orders[2])
