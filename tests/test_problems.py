"""gimpx.problems: builders return (scene, parameters) without touching the scene, the column
measure takes its parameters explicitly, and result files carry their provenance."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import gimpx
from gimpx import problems


@pytest.mark.parametrize("build", [
    lambda: problems.column_problem(2, 4),
    lambda: problems.softening_bar_problem(10),
    lambda: problems.compression_block(),
    lambda: problems.strip_footing(2, 1, steps=2),
    lambda: problems.local_softening_bar(5),
    lambda: problems.shear_band_block(4, gradient=False),
    lambda: problems.cantilever_scene(cells_through=2, steps=2),
], ids=["column", "softening_bar", "block", "footing", "local_bar", "shear_band", "cantilever"])
def test_builders_return_the_scene_and_separately_its_parameters(build):
    problem = build()
    assert isinstance(problem, problems.Problem)
    assert isinstance(problem.scene, gimpx.Scene)
    assert problem.parameters
    for name in ("column", "bar", "block", "footing"):
        assert not hasattr(problem.scene, name), name  # nothing attached to the scene


def test_column_error_takes_the_problem_or_explicit_parameters():
    """The exact stress of the column, written by hand, against column_error: a stress field
    that is the exact one plus 0.1 rho g l0 everywhere has error 0.1."""
    problem = problems.column_problem(2, 4, height=8.0, density=50.0, g=9.0)
    points = problem.scene.points
    exact = -50.0 * 9.0 * (8.0 - points.x0[:, 1])
    points.stress[:, 1, 1] = exact + 0.1 * 50.0 * 9.0 * 8.0
    assert problems.column_error(problem) == pytest.approx(0.1, rel=1e-12)
    assert problems.column_error(problem.scene, 8.0, 50.0, 9.0) == pytest.approx(0.1, rel=1e-12)
    assert problems.column_error(points, 8.0, 50.0, 9.0) == pytest.approx(0.1, rel=1e-12)
    with pytest.raises(gimpx.GimpxError, match="column_error needs height, density and g"):
        problems.column_error(problem.scene)


def test_self_weight_column_is_the_scene_of_column_problem():
    a = problems.self_weight_column(2, 4, E=2e6)
    b = problems.column_problem(2, 4, E=2e6).scene
    assert np.array_equal(a.points.x, b.points.x) and a.material.E == b.material.E


def test_write_result_records_the_provenance(tmp_path):
    started = problems.provenance()
    path = problems.write_result(tmp_path, {"answer": 42.0}, started)
    data = json.loads(path.read_text())
    assert path == tmp_path / "result.json" and data["answer"] == 42.0
    record = data["provenance"]
    assert record["revision"] is None or re.fullmatch(r"[0-9a-f]{40}", record["revision"])
    assert record["dirty"] in (None, True, False)
    for key in ("command", "machine", "ranks", "threads", "date"):
        assert record[key] is not None, key
    assert record["wall_time_s"] >= 0.0 and "start" not in record
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", record["date"])
