"""Runs users can trust from Python: a finished run is not overwritten silently, and a failure
names the cause it can detect."""

import numpy as np
import pytest

import gimpx
from gimpx.problems import self_weight_column


def test_scene_run_refuses_a_directory_holding_a_run_unless_overwrite(tmp_path):
    out = tmp_path / "column"
    self_weight_column(2, 4, steps=2).run(out)
    summary = (out / "summary.json").read_text()
    with pytest.raises(gimpx.GimpxError, match="overwrite=True"):
        self_weight_column(2, 4, steps=3).run(out)
    assert (out / "summary.json").read_text() == summary  # nothing touched
    (out / "notes.txt").write_text("mine")
    solver = self_weight_column(2, 4, steps=3).run(out, overwrite=True)
    assert len(solver.history) == 3
    assert (out / "notes.txt").read_text() == "mine"  # only gimpx's own files go
    assert sorted(p.name for p in (out / "particles").iterdir()) == [
        f"step_{k:05d}.vtp" for k in (1, 2, 3)]


def platen_block(steps: int = 30, small_supports: str = "drop"):
    """A hardening block (1 x 1 in a 2 x 2 grid, h = 0.25) pushed down 0.3 (1.2 cells) by a
    platen on the fixed grid plane y = 1."""
    grid = gimpx.BackgroundGrid.box([0, 0], [2, 2], [8, 8])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([0, 0], [1, 1]))
    material = gimpx.VonMises(E=1000, nu=0.3, sigma_y=1.0, hardening=50.0)
    effects = [gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "roller"),
               gimpx.Dirichlet(1, 1.0, "displacement", components=[1], value=-0.3,
                               name="platen")]
    return gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                       loading=gimpx.Loading(steps=steps), small_supports=small_supports)


def test_a_platen_the_material_has_left_is_named_as_the_cause():
    """Without the small-support extension: the top surface follows the platen down; about a
    cell below the grid plane the plane's nodes keep almost no support and Newton fails at
    every cut. More load steps cannot help:
    the error says that the material left the plane (measured: step 23 of 30, support 0.038
    of a full node's), not "try more load steps"."""
    with pytest.raises(gimpx.ConvergenceError) as err:
        platen_block().run()
    message = str(err.value)
    assert "'platen' sits on the fixed grid plane x[1] = 1" in message
    assert "the material has moved away from it" in message
    assert "try more load steps" not in message


def test_a_platen_leaving_the_material_is_reported_when_the_run_goes_on(caplog):
    """With the small-support extension (the default) the same run goes on to the end, but
    the material lags behind the platen (measured: its top at 0.80 where the platen is at
    0.70): a warning says so, once, at the first step that finds the plane's support lost."""
    with caplog.at_level("WARNING", logger="gimpx"):
        solver = platen_block(small_supports="extend").run()
    warnings = [r.message for r in caplog.records if "moved away from it" in r.message]
    assert len(warnings) == 1 and "'platen' sits on the fixed grid plane" in warnings[0]
    top = float((solver.points.x[:, 1] + solver.points.half_width[:, 1]).max())
    assert top > 0.7 + 0.05  # the lag the warning is about


def test_a_failure_without_a_detected_cause_keeps_the_general_advice():
    scene = platen_block(steps=2)  # the first step yields: one Newton iteration is too few
    scene.solver.max_cuts, scene.solver.max_iterations = 0, 1
    with pytest.raises(gimpx.ConvergenceError, match="try more load steps") as err:
        scene.run()
    assert "moved away" not in str(err.value)
    assert np.isfinite(scene.points.stress).all()
