"""A load step whose points start their stencils at the same nodes as the last step's reuses
its pattern and matrix: the results are those of a run that builds them every step."""

import numpy as np

import gimpx
from gimpx.problems import compression_block, self_weight_column


def run(scene, reuse: bool):
    solver = gimpx.Solver(scene.validate())
    solver.reuse_pattern = reuse
    solver.run()
    solver.close()
    return solver


def test_fixed_points_reuse_the_pattern_and_give_the_same_results():
    """Fixed points (a von Mises block that yields, 14 steps): every step after the first
    reuses the pattern; stresses, state and reactions are bit for bit those of rebuilding."""
    def block():
        scene = compression_block("ugimp", E=1e3, cells=(4, 4)).scene
        scene.move_points = False
        return scene

    kept, rebuilt = run(block(), True), run(block(), False)
    assert kept.pattern_reuses == len(kept.history) - 1 and rebuilt.pattern_reuses == 0
    np.testing.assert_array_equal(kept.points.stress, rebuilt.points.stress)
    np.testing.assert_array_equal(kept.points.state["eq_plastic_strain"],
                                  rebuilt.points.state["eq_plastic_strain"])
    for a, b in zip(kept.history, rebuilt.history, strict=True):
        assert a.iterations == b.iterations and a.reactions == b.reactions


def test_moving_points_reuse_until_a_point_changes_its_group():
    """Moving points: a stiff column (settlement far below a cell) keeps its stencil groups
    and reuses the pattern in every step after the first; a soft one (E = 3e4: 13 % of its
    height) has points crossing into other groups in every step and rebuilds. Both equal
    rebuilding every step."""
    for E, reuses in ((1e6, 9), (3e4, 0)):
        kept = run(self_weight_column(2, 20, E=E, steps=10, scheme="mpm"), True)
        rebuilt = run(self_weight_column(2, 20, E=E, steps=10, scheme="mpm"), False)
        assert kept.pattern_reuses == reuses and rebuilt.pattern_reuses == 0
        np.testing.assert_array_equal(kept.points.x, rebuilt.points.x)
        np.testing.assert_array_equal(kept.points.stress, rebuilt.points.stress)


def test_gradient_scenes_reuse_the_pattern_and_give_the_same_results():
    """With the Hermite field (the 1D softening bar past its peak, the 2D softening block
    with a weak corner, both with fixed points): every step after the first reuses the
    two-field pattern, grown where plastic points fell outside it; stresses, the multiplier
    and the iterations are bit for bit those of rebuilding every step."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from mpi_cases import gradient_bar, gradient_block

    for build in (gradient_bar, gradient_block):
        def scene(build=build):
            s = build()
            s.move_points = False
            return s

        kept, rebuilt = run(scene(), True), run(scene(), False)
        assert kept.pattern_reuses >= len(kept.history) - 1 > 0  # (a step may build twice)
        assert rebuilt.pattern_reuses == 0
        np.testing.assert_array_equal(kept.points.stress, rebuilt.points.stress)
        for key in kept.points.state:
            np.testing.assert_array_equal(kept.points.state[key], rebuilt.points.state[key])
        for a, b in zip(kept.history, rebuilt.history, strict=True):
            assert a.iterations == b.iterations and a.reactions == b.reactions
