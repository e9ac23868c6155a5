"""Adaptive sub-steps (``[solver] adaptive``): the size grows after easy sub-steps, is kept
from step to step, never exceeds the step's own increment; the settings are checked."""

from pathlib import Path

import numpy as np
import pytest

import gimpx
from gimpx import problems
from gimpx.solver import Solver


def elastic_bar(steps: int):
    """The 1D bar of the softening demo, elastic throughout (its end shortened by 1e-3):
    every sub-step is linear, one Newton iteration."""
    problem = problems.softening_bar_problem(20, steps=steps, end_displacement=1e-3)
    problem.scene.solver.adaptive = True
    return problem.scene


def test_sub_steps_grow_by_the_growth_factor_after_easy_ones():
    """From a kept size of 0.05 the sub-steps of one step to load factor 1 are 0.05 x 1.5^k
    until the remainder: 0.05, 0.075, 0.1125, 0.16875, 0.253125 and the remainder 0.340625
    (six sub-steps), and the stress at the end is the one of a single step (1e-12)."""
    scene = elastic_bar(1)
    solver = Solver(scene)
    solver._substep = 0.05
    record = solver.advance(1.0, 1)
    sizes = [0.05 * 1.5**k for k in range(5)]
    assert sum(sizes) < 1.0 < sum(sizes) + 0.05 * 1.5**5
    assert len(record.substeps) == 6 and all(n == 1 for n in record.substeps)
    reference = elastic_bar(1)
    reference.solver.adaptive = False
    one = Solver(reference)
    one.advance(1.0, 1)
    np.testing.assert_allclose(solver.points.stress, one.points.stress, atol=1e-12)
    solver.close()
    one.close()


def test_the_kept_size_never_exceeds_the_steps_own_increment():
    """Four steps of 0.25 each: from the first sub-step on the size is at most 0.25, so each
    step takes one sub-step."""
    scene = elastic_bar(4)
    solver = Solver(scene)
    for k, factor in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(factor, k)
        assert record.substeps == [1]
        assert solver._substep <= 0.25 + 1e-15
    solver.close()


def test_adaptive_settings_are_checked_and_read_from_toml(tmp_path):
    base = (Path(__file__).resolve().parents[1] / "demos" / "scenes" / "column_2d.toml"
            ).read_text()
    toml = tmp_path / "scene.toml"
    toml.write_text(base + "\n[solver]\nadaptive = true\neasy = 7\ngrowth = 2.0\n")
    scene = gimpx.Scene.from_toml(toml)
    assert (scene.solver.adaptive, scene.solver.easy, scene.solver.growth) == (True, 7, 2.0)
    for key, value, message in (("adaptive", "1", "adaptive must be true or false"),
                                ("growth", "0.5", "growth must be >= 1"),
                                ("easy", "0", "solver easy")):
        toml.write_text(base + f"\n[solver]\n{key} = {value}\n")
        with pytest.raises(gimpx.GimpxError, match=message):
            gimpx.Scene.from_toml(toml).validate()
