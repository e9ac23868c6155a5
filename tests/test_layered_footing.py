"""The stiff footing body pushed into two-layer clay (demos/layered_footing.py), reduced:
h = B/8 and 10 steps to 0.02 B."""

import numpy as np
import pytest

from demos import layered_footing as demo
from gimpx.problems import PRANDTL


@pytest.fixture(scope="module")
def runs():
    return {case: demo.run(case, keep=True, cells_per_B=8, steps=10, penetration=0.02)
            for case in demo.CASES}


def test_the_scene_holds_three_materials_on_their_own_points(runs):
    """The body's points are the footing material (elastic: no plastic strain), the soil's
    above -H1 the upper layer's, below it the lower one's."""
    points = runs["strong_over_soft"]["kept"]
    assert np.array_equal(np.unique(points.material), [0, 1, 2])
    body = points.material == 2
    assert np.all(points.x0[body, 1] > 0.0) and np.all(points.x0[~body, 1] < 0.0)
    assert np.all(points.x0[points.material == 0, 1] > -demo.H1 * demo.B)
    assert np.all(points.x0[points.material == 1, 1] < -demo.H1 * demo.B)
    assert np.all(points.state["eq_plastic_strain"][body] == 0.0)
    assert np.any(points.state["eq_plastic_strain"][points.material == 1] > 0.0)


def test_the_layers_order_the_loads_as_the_mechanisms_demand(runs):
    """Every case reaches 0.02 B. Uniform: above Prandtl's (2 + pi) c_u by this coarse
    grid's error (measured +19 %). Strong over soft: above the soft layer's own
    (2 + pi) c_u2 (measured 7.19 c_u2: the strong layer adds its shear) and below the strong
    layer's (2 + pi) c_u1 = 10.3 c_u2, within 2 % of the punching-shear estimate
    (2 + pi) c_u2 + 2 c_u1 H1 / B = 7.14 c_u2 (measured +0.7 %, a coarse grid's error and
    the estimate's offsetting). Soft over strong: above the uniform case on the same grid
    (the strong base confines the mechanism; measured 1.29x)."""
    for r in runs.values():
        assert r["failure"] is None, r["failure"]
    uniform = runs["uniform"]["q_over_cu1"][-1]
    assert 1.0 < uniform / PRANDTL < 1.25
    sos = runs["strong_over_soft"]
    q_c2 = sos["q_over_cu1"][-1] * sos["c_upper"] / sos["c_lower"]
    assert PRANDTL < q_c2 < PRANDTL * sos["c_upper"] / sos["c_lower"]
    punching = demo.references(sos["c_upper"], sos["c_lower"])["punching"]
    assert sos["q_over_cu1"][-1] == pytest.approx(punching, rel=0.02)
    assert runs["soft_over_strong"]["q_over_cu1"][-1] > 1.2 * uniform
