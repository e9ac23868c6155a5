"""The vertical cut beyond collapse (demos/cut_flow.py): indirect control carries the flow
past the collapse load at finite strain with moving points."""

from __future__ import annotations

import numpy as np
import pytest

import gimpx
from demos.cut_flow import flow_problem, follow


def test_cut_flows_past_the_collapse_load_with_the_line_search():
    """Seven steps of 0.01 H in the controlled settlement (the demo's scene: h = H/10, 5
    empty cells, finite strain, E / c_u = 1e3, threshold 0.2): without the line search the
    sixth step fails (points invert in a Newton iterate at every cut; measured), with it
    every step converges. The load stays between the geometrically linear plateau (3.88;
    the fitted grid gives 3.88, tests/test_empty_cells.py) and +11 % above it (measured
    +10.4 % at step 6: the slumping shape's own collapse load rises, demos/cut_flow.py),
    and the crest settles monotonically."""
    problem, ids = flow_problem(steps=7)
    rows = follow(problem, ids)
    assert rows["failure"] is None, rows["failure"]
    N = np.array(rows["N"][1:])
    assert np.all(N > 3.85) and np.all(N < 1.11 * 3.88), N
    assert np.all(np.diff(rows["crest_settlement"]) > 0.0)
    np.testing.assert_allclose(rows["mean_settlement"][1:], 0.01 * np.arange(1, 8), rtol=1e-9)


def test_line_search_and_predictor_are_read_from_toml(tmp_path):
    """``[solver] line_search`` and ``predictor`` reach the solver settings; a bad predictor
    is refused with one message."""
    from pathlib import Path

    base = (Path(__file__).resolve().parents[1] / "demos" / "scenes" / "column_2d.toml").read_text()
    toml = tmp_path / "scene.toml"
    toml.write_text(base + '\n[solver]\nline_search = 4\npredictor = "secant"\n')
    scene = gimpx.Scene.from_toml(toml)
    assert (scene.solver.line_search, scene.solver.predictor) == (4, "secant")
    toml.write_text(base + '\n[solver]\npredictor = "linear"\n')
    with pytest.raises(gimpx.GimpxError, match="predictor must be 'zero' or 'secant'"):
        gimpx.Scene.from_toml(toml).validate()
