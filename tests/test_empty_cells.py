"""A body inside a larger grid: reactions as the full nodal force balance, rigid motions that
converge in one Newton iteration, collapse named as collapse, and the extension of nodes with
a sliver of support (docs/empty_cells.md)."""

from __future__ import annotations

import numpy as np
import pytest

from gimpx.problems import self_weight_column


@pytest.mark.parametrize("points_per_cell", [1, 2])
def test_base_reaction_of_a_column_is_its_weight(points_per_cell):
    """The base reaction of the self-weight column equals its weight rho g h l0 (the body
    force on the base nodes included; the internal force alone gives (1 - h/(2 l0)) of it)."""
    scene = self_weight_column(2, 20, points_per_cell=points_per_cell)
    col = scene.column
    record = scene.run().history[-1]
    weight = col["density"] * col["g"] * col["height"] * (col["height"] / 20)
    assert abs(record.reactions["roller_y=0"][1] / weight - 1.0) < 1e-10
    assert abs(record.reactions["roller_y=0"][0]) < 1e-10 * weight
