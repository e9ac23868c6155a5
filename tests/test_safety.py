"""The factor of safety by strength reduction: the reduced strengths, Bishop's method against
Taylor's vertical cut and the Bishop & Morgenstern chart value, the undrained vertical cut
against Taylor's stability number, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

import gimpx
from gimpx.cli import main
from gimpx.limit_equilibrium import bishop_circle, bishop_slope
from gimpx.materials.dispatch import MaterialSet
from gimpx.problems import vertical_cut
from gimpx.safety import factor_of_safety, reduce_strength, write_safety

#: Taylor (1937): the stability number gamma H_c / c_u of a vertical cut, phi = 0 (0.261^-1)
TAYLOR_VERTICAL = 3.83


def test_reduced_strengths_by_hand():
    F = 1.6
    mc = reduce_strength(gimpx.MohrCoulomb(1e4, 0.3, 8.0, 30.0, 10.0, residual_cohesion=2.0),
                         F)
    assert mc.cohesion == pytest.approx(5.0) and mc.residual_cohesion == pytest.approx(1.25)
    assert np.tan(np.radians(mc.friction_angle)) == pytest.approx(np.tan(np.radians(30)) / F)
    assert np.tan(np.radians(mc.dilation_angle)) == pytest.approx(np.tan(np.radians(10)) / F)
    dp = reduce_strength(gimpx.DruckerPrager(1e4, 0.3, 8.0, 30.0, match="outer"), F)
    assert dp.match == "outer" and dp.cohesion == pytest.approx(5.0)
    assert dp.dilation_angle == pytest.approx(dp.friction_angle)  # associated stays so
    vm = reduce_strength(gimpx.VonMises(1e4, 0.3, 4.0, hardening=100.0), F)
    assert vm.sigma_y == pytest.approx(2.5) and vm.hardening == pytest.approx(62.5)
    elastic = gimpx.LinearElastic(1e4, 0.3)
    both = reduce_strength(MaterialSet({"soil": gimpx.VonMises(1e4, 0.3, 4.0),
                                        "footing": elastic}), F)
    assert both.materials["footing"] is elastic
    assert both.materials["soil"].sigma_y == pytest.approx(2.5)


def test_bishop_on_a_vertical_cut_gives_taylors_number():
    """phi = 0: Bishop's simplified method is the moment balance of the circle; the
    critical toe circle of a vertical cut gives gamma H / c_u = 3.83 (Taylor 1937)."""
    F, _ = bishop_slope(1.0, 0.0, 2.5, 1.0, 0.0, 1.0)
    assert F == pytest.approx(TAYLOR_VERTICAL, rel=2e-3)


def test_bishop_on_griffiths_lanes_slope_gives_the_chart_value():
    """2:1 slope, c' / (gamma H) = 0.05, phi' = 20 degrees, D = 1: 1.38 from Bishop &
    Morgenstern's charts (as Griffiths & Lane 1999 quote them)."""
    F, (xc, yc, R) = bishop_slope(10.0, 20.0, 12.0, 10.0, 20.0, 20.0)
    assert F == pytest.approx(1.38, abs=0.01)
    assert bishop_circle((xc, yc), R, 10.0, 12.0, 32.0, 10.0, 20.0, 20.0) == pytest.approx(F)
    # a circle that does not leave through the ground is refused
    assert bishop_circle((20.0, 5.0), 1.0, 10.0, 12.0, 32.0, 10.0, 20.0, 20.0) == np.inf


def cut(n=10):
    """The vertical cut of gimpx.problems with gamma H / c_u = 3 at load factor 1."""
    scene = vertical_cut(n, 1, factors=[0.25, 0.5, 0.75, 1.0]).scene
    scene.effects[0] = gimpx.Gravity([0.0, -3.0])
    scene.solver.max_cuts = 2
    return scene


def test_undrained_vertical_cut_against_taylors_stability_number():
    """F = N_s c_u / (gamma H) = 3.83 / 3 = 1.277; measured 1.289 (+1 %) at H / h = 10."""
    scene = cut()
    before = scene.points.x.copy()
    result = factor_of_safety(scene, tolerance=0.01)
    assert result.factor == pytest.approx(TAYLOR_VERTICAL / 3.0, rel=0.05)
    assert result.factor < result.failed_at <= 1.01 * result.factor + 1e-12
    assert all(t.stable == (t.F <= result.factor) for t in result.trials)
    assert np.array_equal(scene.points.x, before)  # the scene is not changed
    m = result.mechanism()
    assert np.linalg.norm(m, axis=1).max() > 0.0


def test_runaway_of_the_control_point_counts_as_failure():
    scene = cut()
    result = factor_of_safety(scene, tolerance=0.05, control=[2.45, 0.95], runaway=1.2)
    assert any(t.reason and "control point moved" in t.reason for t in result.trials)
    assert result.factor < TAYLOR_VERTICAL / 3.0


@pytest.mark.parametrize("kwargs, message", [
    ({"lower": 0.0}, "lower > 0"),
    ({"tolerance": 2.0}, "tolerance < 1"),
    ({"upper": 0.5}, "must exceed the lower"),
    ({"runaway": 0.5}, "ratio > 1"),
    ({"control": [1.0]}, "2 coordinates"),
])
def test_bad_study_settings_are_refused(kwargs, message):
    with pytest.raises(gimpx.GimpxError, match=message):
        factor_of_safety(cut(4), **kwargs)


def test_an_elastic_material_has_no_strength_to_reduce():
    class Odd(gimpx.LinearElastic):
        pass

    with pytest.raises(gimpx.GimpxError, match="no strength"):
        reduce_strength(gimpx.materials.base.Material(), 2.0)
    assert isinstance(reduce_strength(Odd(1.0, 0.0), 2.0), Odd)


CUT_TOML = """
[grid]
lower = [0.0, 0.0]
upper = [2.5, 1.0]
cells = [25, 10]

[[body]]
points_per_cell = 1
density = 1.0

[material]
type = "von_mises"
E = 1.0e4
nu = 0.3
sigma_y = 1.7320508075688772

[[effects]]
type = "gravity"
g = [0.0, -3.0]

[[effects]]
type = "dirichlet"
axis = 0
position = 0.0
kind = "roller"

[[effects]]
type = "dirichlet"
axis = 1
position = 0.0
kind = "fixed"

[loading]
factors = [0.25, 0.5, 0.75, 1.0]

[solver]
max_cuts = 2
"""


def test_cli_safety_writes_the_factor_and_the_mechanism(tmp_path, capsys):
    scene = tmp_path / "cut.toml"
    scene.write_text(CUT_TOML)
    code = main(["safety", str(scene), "--out", str(tmp_path / "out"), "--tolerance", "0.02"])
    assert code == 0
    record = json.loads((tmp_path / "out" / "safety.json").read_text())
    assert record["factor_of_safety"] == pytest.approx(TAYLOR_VERTICAL / 3.0, rel=0.05)
    assert (tmp_path / "out" / "safety_mechanism.png").stat().st_size > 1000
    assert "factor of safety F =" in capsys.readouterr().out


def test_cli_safety_bad_input_is_one_error(tmp_path, capsys):
    scene = tmp_path / "cut.toml"
    scene.write_text(CUT_TOML)
    assert main(["safety", str(scene), "--tolerance", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("gimpx: error: strength reduction needs") == 1 and "Traceback" not in err


def test_write_safety_files(tmp_path):
    result = factor_of_safety(cut(4), tolerance=0.05)
    files = write_safety(result, tmp_path, picture=False)
    assert json.loads(files["json"].read_text())["trials"][0]["F"] == 1.0


def test_griffiths_lanes_slope_on_a_coarse_grid_against_bishop():
    """The slope of demos/slope_safety.py on its coarsest grid (H / h = 10, fixed points):
    F within 5 % of Bishop's 1.384 (the demo measures +0.2 % here, -0.35 % at H / h = 40),
    and a mechanism that the fixed points carry (the grid's displacement)."""
    from gimpx.problems import homogeneous_slope

    result = factor_of_safety(homogeneous_slope(10).scene, tolerance=0.02)
    assert result.factor == pytest.approx(1.384, rel=0.05)
    assert all(t.control_displacement > 0.0 for t in result.trials if t.stable)
    m = np.linalg.norm(result.mechanism(), axis=1)
    assert m.max() > 0.0
    toe = np.argmin(np.linalg.norm(result.stable_points.x0 - [31.0, 0.5], axis=1))
    back = np.argmin(np.linalg.norm(result.stable_points.x0 - [1.0, 5.0], axis=1))
    assert m[toe] > 10 * m[back]  # the toe slides, the back of the slope stays
