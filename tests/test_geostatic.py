"""The geostatic step: the in-situ stress against its closed form, set at zero displacement,
reported as step 0, and a first load step that starts in equilibrium."""

from __future__ import annotations

import json

import numpy as np
import pytest

import gimpx
from gimpx.materials.dispatch import MaterialSet

RHO, G, H, WIDTH, K0 = 2000.0, 10.0, 4.0, 2.0, 0.6


def ground(material=None, K0=K0, cells=8, finite=False, layers=False, steps=1, ppc=2,
           extra=()):
    """Level ground WIDTH x H (cells per H), rollers on the sides, fixed base, gravity."""
    h = H / cells
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [WIDTH, H + 2 * h],
                                    [round(WIDTH / h), cells + 2])
    if layers:
        low = gimpx.MaterialPoints.seed(grid, ppc, RHO, box=([0, 0], [WIDTH, H / 2]))
        up = gimpx.MaterialPoints.seed(grid, ppc, 0.5 * RHO, box=([0, H / 2], [WIDTH, H]),
                                       material=1)
        points = gimpx.MaterialPoints.concatenate([low, up])
    else:
        points = gimpx.MaterialPoints.seed(grid, ppc, RHO, box=([0, 0], [WIDTH, H]))
    effects = [gimpx.Gravity([0.0, -G]), gimpx.Geostatic(K0),
               gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(0, WIDTH, "roller"),
               gimpx.Dirichlet(1, 0.0, "fixed"), *extra]
    if finite:
        effects.append(gimpx.FiniteStrain())
    material = material or gimpx.LinearElastic(1e7, 0.3)
    return gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                       loading=gimpx.Loading(steps=steps))


def test_k0_stress_against_the_closed_form_at_zero_displacement():
    scene = ground()
    solver = gimpx.Solver(scene)
    record = solver.before_loading()
    p = solver.points
    y = p.x[:, 1]
    sigma_v = RHO * G * (H - y)
    assert record.step == 0 and record.iterations == 0
    scale = RHO * G * H
    assert np.abs(p.stress[:, 1, 1] + sigma_v).max() <= 1e-12 * scale
    assert np.abs(p.stress[:, 0, 0] + K0 * sigma_v).max() <= 1e-12 * scale
    assert np.abs(p.stress[:, 2, 2] + K0 * sigma_v).max() <= 1e-12 * scale
    assert np.abs(p.stress[:, 0, 1]).max() == 0.0
    assert np.array_equal(p.x, p.x0)
    E, nu = 1e7, 0.3
    eps_yy = (-sigma_v + nu * 2 * K0 * sigma_v) / E  # eps = ((1 + nu) s - nu tr s) / E
    assert np.abs(p.strain[:, 1, 1] - eps_yy).max() <= 1e-12 * np.abs(eps_yy).max()


def test_two_layers_sum_their_weights():
    scene = ground(material=MaterialSet({"a": gimpx.LinearElastic(1e7, 0.3),
                                         "b": gimpx.LinearElastic(2e6, 0.2)}), layers=True)
    solver = gimpx.Solver(scene)
    solver.before_loading()
    p = solver.points
    y = p.x[:, 1]
    exact = np.where(y > H / 2, 0.5 * RHO * G * (H - y),
                     0.5 * RHO * G * H / 2 + RHO * G * (H / 2 - y))
    assert np.abs(p.stress[:, 1, 1] + exact).max() <= 1e-12 * RHO * G * H


@pytest.mark.parametrize("finite", [False, True])
@pytest.mark.parametrize("material", [
    gimpx.LinearElastic(1e7, 0.3),
    gimpx.MohrCoulomb(1e7, 0.3, 2e4, 30.0, 5.0),
    gimpx.DruckerPrager(1e7, 0.3, 2e4, 30.0, 5.0, match="plane_strain"),
])
def test_the_first_load_step_starts_in_equilibrium(material, finite):
    """Gravity unchanged (a dead load after step 0): Newton converges at its first check,
    the points do not move and the stress stays the in-situ one."""
    scene = ground(material=material, finite=finite, steps=2)
    solver = scene.run()
    assert solver.initial_step is not None
    for record in solver.history:
        assert record.iterations <= 1, record
    p = scene.points
    assert np.abs(p.displacement).max() <= 1e-12 * H
    sigma_v = RHO * G * (H - p.x0[:, 1])
    assert np.abs(p.stress[:, 1, 1] + sigma_v).max() <= 1e-9 * RHO * G * H
    assert np.abs(p.state.get("eq_plastic_strain", np.zeros(1))).max() == 0.0
    # reactions of the dead gravity: the weight on the base, the K0 thrust on the sides
    reactions = solver.history[-1].reactions
    assert reactions["fixed_y=0"][1] == pytest.approx(RHO * G * H * WIDTH, rel=1e-12)
    assert reactions["roller_x=0"][0] == pytest.approx(K0 * RHO * G * H**2 / 2, rel=1e-12)


def test_elastic_gravity_step_gives_the_confined_column():
    """Without K0: an elastic gravity step; laterally confined, sigma_x = nu / (1 - nu)
    sigma_y, and Q1 gives in each cell the exact stress at its centre."""
    nu, cells = 0.25, 8
    h = H / cells
    scene = ground(material=gimpx.MohrCoulomb(1e7, nu, 1e5, 30.0), K0=None, cells=cells)
    solver = scene.run()
    p = scene.points
    centre = (np.floor(p.x0[:, 1] / h) + 0.5) * h
    sigma_y = -RHO * G * (H - centre)
    assert np.abs(p.stress[:, 1, 1] - sigma_y).max() <= 1e-9 * RHO * G * H
    assert np.abs(p.stress[:, 0, 0] - nu / (1 - nu) * sigma_y).max() <= 1e-9 * RHO * G * H
    assert solver.initial_step.iterations == 1
    assert solver.history[0].iterations <= 1
    assert np.abs(p.displacement).max() <= 1e-12 * H


def test_step_zero_in_the_output_and_summary(tmp_path):
    scene = ground(steps=2)
    scene.run(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["initial_step"]["step"] == 0
    assert [s["step"] for s in summary["steps"]] == [1, 2]
    names = sorted(f.name for f in (tmp_path / "particles").glob("*.vtp"))
    assert names == ["step_00000.vtp", "step_00001.vtp", "step_00002.vtp"]
    from gimpx.io import read_vtp_arrays

    zero = read_vtp_arrays(tmp_path / "particles" / "step_00000.vtp")
    assert np.abs(zero["displacement"]).max() == 0.0
    assert zero["stress"][:, 4].min() < -0.9 * RHO * G * H


def test_a_resumed_run_keeps_step_zero(tmp_path):
    class Stop(Exception):
        pass

    def progress(record, n):
        if record.step == 1:
            raise Stop

    full = ground(steps=2, extra=[gimpx.PointLoad([0.0, -1e4], near=[1.0, H])])
    full.run(tmp_path / "full")
    cut = ground(steps=2, extra=[gimpx.PointLoad([0.0, -1e4], near=[1.0, H])])
    with pytest.raises(Stop):
        cut.run(tmp_path / "cut", progress=progress)
    again = ground(steps=2, extra=[gimpx.PointLoad([0.0, -1e4], near=[1.0, H])])
    solver = gimpx.checkpoint.resume(again, tmp_path / "cut")
    assert solver.initial_step is not None and solver.initial_step.step == 0
    solver.run()
    scale = np.abs(full.points.stress).max()
    assert np.abs(solver.points.stress - full.points.stress).max() <= 1e-12 * scale


@pytest.mark.parametrize("effects, message", [
    ([gimpx.Geostatic(0.5)], "the scene has none"),
    ([gimpx.Gravity([0.0, -G]), gimpx.Geostatic(-0.5)], "K0 must be >= 0"),
    ([gimpx.Gravity([1.0, -G]), gimpx.Geostatic(0.5)], "vertical, downwards"),
    ([gimpx.Gravity([0.0, -G]), gimpx.Geostatic(0.5), gimpx.Geostatic()], "twice"),
])
def test_bad_geostatic_input_is_refused(effects, message):
    scene = ground()
    scene.effects = [*effects, *[e for e in scene.effects
                                 if isinstance(e, gimpx.Dirichlet)]]
    with pytest.raises(gimpx.GimpxError, match=message):
        scene.validate()


def test_the_scene_keeps_its_gravity_ramped():
    scene = ground()
    scene.validate()
    assert not any(e.dead for e in scene.effects if isinstance(e, gimpx.Gravity))
