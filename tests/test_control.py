"""Indirect displacement control follows a softening branch that snaps back."""

import numpy as np
import pytest

import gimpx
from gimpx.solver import IndirectControl

E, SIGMA_Y, SIGMA_WEAK, H = 1000.0, 1.0, 0.9, -100.0


def softening_bar(total: float, steps: int):
    """A 1D bar (L = 10, 20 cells, MPM) fixed at x = 0, pulled by a point load at its end, with
    one weak softening cell [4.5, 5]; the control is the elongation between the points at 4.25
    and 5.75, across the weak cell."""
    grid = gimpx.BackgroundGrid.box([0.0], [11.0], [22])
    points = gimpx.MaterialPoints.seed(grid, 2, 0.0, box=([0.0], [10.0]))
    material = gimpx.VonMises(E, 0.0, SIGMA_Y, hardening=H)
    points.state = material.initial_state(points.count)
    weak = (points.x[:, 0] > 4.5) & (points.x[:, 0] < 5.0)
    points.state["sigma_y0"][weak] = SIGMA_WEAK
    end = int(np.argmax(points.x[:, 0]))
    ia = int(np.argmin(np.abs(points.x[:, 0] - 4.25)))
    ib = int(np.argmin(np.abs(points.x[:, 0] - 5.75)))
    control = IndirectControl(ids=[ia, ib], signs=[-1.0, 1.0], component=0, total=total)
    scene = gimpx.Scene(
        grid=grid, points=points, material=material,
        effects=[gimpx.Dirichlet(0, 0.0, "fixed"), gimpx.PointLoad([1.0], ids=[end])],
        scheme="mpm", loading=gimpx.Loading(steps=steps, control=control),
    )
    return scene, end


def exact_stress(delta):
    """Elastic: delta = 1.5 sigma / E; softening: delta = 1.5 sigma/E + 0.5 (sigma_w - sigma)/(-H)
    (1.0 of elastic bar and the 0.5 weak cell between the control points)."""
    elastic = delta * E / 1.5
    softening = (0.5 * SIGMA_WEAK / -H - delta) / (0.5 / -H - 1.5 / E)
    return np.where(elastic <= SIGMA_WEAK, elastic, softening)


def test_indirect_control_follows_the_softening_branch_through_snap_back():
    scene, end = softening_bar(total=0.004, steps=16)
    solver = gimpx.Solver(scene.validate())
    u_end, lam = [], []
    for k, target in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(target, k)
        u_end.append(solver.points.displacement[end, 0])
        lam.append(record.load_factor)
    delta = scene.loading.factors()
    # the particles move with the deformation between steps (strains up to ~1e-2 in the weak
    # cell), so the lengths of the closed form hold to that order: measured max deviation
    # 2.6e-3 sigma_weak
    assert np.abs(np.array(lam) - exact_stress(delta)).max() < 5e-3 * SIGMA_WEAK
    softening = delta > 1.5 * SIGMA_WEAK / E
    assert softening.sum() >= 8
    # snap-back: on the softening branch both the load and the end displacement decrease
    assert np.all(np.diff(np.array(lam)[softening]) < 0)
    assert np.all(np.diff(np.array(u_end)[softening]) < 0)


def test_indirect_control_checks_its_input():
    scene, _ = softening_bar(total=0.004, steps=4)
    scene.loading.control.ids = [0, 10_000]
    with pytest.raises(gimpx.GimpxError, match="do not exist"):
        scene.validate()
    scene, _ = softening_bar(total=0.004, steps=4)
    scene.effects = scene.effects[:1]
    with pytest.raises(gimpx.GimpxError, match="needs a force effect"):
        scene.validate()
