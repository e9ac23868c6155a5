"""Inputs that used to be accepted silently: clipped bodies, a default Poisson's ratio, locking
without B-bar, grids too large for the memory."""

import logging
import time

import numpy as np
import pytest

import gimpx
from gimpx.errors import GimpxError
from gimpx.grid import GRID_BYTES_PER_CELL, check_grid_size, grid_memory_estimate
from gimpx.materials import (
    DruckerPrager,
    LinearElastic,
    MaterialSet,
    MohrCoulomb,
    VonMises,
    locking_warning,
    plastic_locking_warning,
)
from gimpx.points import MaterialPoints


@pytest.fixture(scope="module")
def grid():
    return gimpx.BackgroundGrid.box([0.0, 0.0], [2.0, 1.0], [4, 2])


# -- body boxes ----------------------------------------------------------------------------------
def test_box_reaching_outside_the_grid_is_refused(grid):
    with pytest.raises(GimpxError) as info:
        MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [2.5, 1.0]))
    message = str(info.value)
    assert "[0.0, 0.0] to [2.5, 1.0]" in message  # the box
    assert "grid from [0.0, 0.0] to [2.0, 1.0]" in message  # the grid bounds
    assert "(axis 0)" in message
    assert "clip = true" in message and "Shrink the box" in message  # the fixes


def test_box_below_the_grid_is_refused(grid):
    with pytest.raises(GimpxError, match=r"axis 1\)"):
        MaterialPoints.seed(grid, 2, 1.0, box=([0.0, -0.5], [1.0, 1.0]))


def test_clip_keeps_the_part_inside(grid, caplog):
    with caplog.at_level(logging.INFO, logger="gimpx"):
        points = MaterialPoints.seed(grid, 2, 1.0, box=([1.0, -3.0], [9.0, 9.0]), clip=True)
    # the right half of the grid: 2 x 2 cells, 2 x 2 points each
    assert points.count == 16
    assert np.isclose(points.volume.sum(), 1.0)
    assert points.x[:, 0].min() > 1.0
    assert "clipped to the grid" in caplog.text


def test_box_on_the_grid_boundary_is_accepted(grid):
    points = MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [2.0, 1.0]))
    assert points.count == 4 * 2 * 4
    # rounding: a box edge that equals the grid edge up to float error
    grid3 = gimpx.BackgroundGrid.box([0.0], [0.3], [3])
    assert MaterialPoints.seed(grid3, 1, 1.0, box=([0.0], [0.1 + 0.2])).count == 3


def test_inverted_box_and_bad_clip_are_refused(grid):
    with pytest.raises(GimpxError, match="upper .* must exceed its lower"):
        MaterialPoints.seed(grid, 2, 1.0, box=([1.0, 1.0], [0.0, 0.0]), clip=True)
    with pytest.raises(GimpxError, match="clip must be true or false"):
        MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.0, 1.0]), clip="yes")


# -- material constants ----------------------------------------------------------------------------
def test_poisson_ratio_has_no_default():
    with pytest.raises(TypeError, match="nu"):
        LinearElastic(1e6)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="nu"):
        VonMises(1e6, sigma_y=1.0)  # type: ignore[call-arg]
    assert LinearElastic(1e6, 0.25).nu == 0.25


def test_scene_without_nu_names_the_key():
    data = {
        "grid": {"lower": [0.0, 0.0], "upper": [1.0, 1.0], "cells": [2, 2]},
        "body": [{"points_per_cell": 1, "density": 1.0}],
        "material": {"type": "linear_elastic", "E": 1e6},
    }
    with pytest.raises(GimpxError, match="'nu'"):
        gimpx.Scene.from_dict(data)


# -- locking -------------------------------------------------------------------------------------
@pytest.mark.parametrize("nu", [0.49, 0.4999])
def test_locking_warning_for_nearly_incompressible_without_bbar(nu):
    message = locking_warning(LinearElastic(1e6, nu), uses_bbar=False, points_per_cell=4.0)
    assert message is not None
    assert f"nu = {nu:g}" in message and "4 points per cell" in message
    assert "bbar" in message


@pytest.mark.parametrize("material, uses_bbar, ppc", [
    (LinearElastic(1e6, 0.4899), False, 4.0),  # compressible enough
    (LinearElastic(1e6, 0.495), True, 4.0),  # B-bar is on
    (LinearElastic(1e6, 0.495), False, 1.0),  # one point per cell
    (VonMises(1e6, 0.3, 1.0), False, 9.0),
    (object(), False, 4.0),  # a material without nu
])
def test_no_locking_warning(material, uses_bbar, ppc):
    assert locking_warning(material, uses_bbar, ppc) is None


def test_locking_warning_for_von_mises():
    assert locking_warning(VonMises(1e6, 0.49, 1.0), False, 9.0) is not None


# -- grid sizes ----------------------------------------------------------------------------------
def test_huge_grid_is_refused_before_allocation():
    start = time.perf_counter()
    with pytest.raises(GimpxError) as info:
        gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [1e5, 1e5])  # floats, as from TOML
    assert time.perf_counter() - start < 5.0
    message = str(info.value)
    assert "[100000, 100000] cells (1e+10 cells)" in message  # ints, not 100000.0
    assert "4.55 TiB" in message  # 1e10 cells x 500 B
    assert "use fewer cells" in message


def test_grid_beyond_int64_is_refused():
    with pytest.raises(GimpxError, match="use fewer cells"):
        gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [1e20, 2])


def test_grid_size_against_the_available_memory():
    gib = 2**30
    assert grid_memory_estimate([2000, 2000]) == 4_000_000 * GRID_BYTES_PER_CELL[2]
    check_grid_size([1000, 1000], available=gib)  # 5e8 B fit in 1 GiB
    with pytest.raises(GimpxError, match="needs about 1.86 GiB .* has 1 GiB available"):
        check_grid_size([2000, 2000], available=gib)
    with pytest.raises(GimpxError, match="needs about 1.12 GiB"):
        check_grid_size([100, 100, 100], available=gib)


def test_normal_grid_is_built():
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [8.0, 4.0])
    assert grid.cells.tolist() == [8, 4]


@pytest.mark.parametrize("material, uses_bbar, ppc, expected", [
    (VonMises(1e6, 0.3, 1.0), False, 4.0, 'type = "bbar", patch = "cell")'),
    (DruckerPrager(1e4, 0.3, 1.0, 20.0), False, 4.0, 'dilatancy = "patch")'),
    (DruckerPrager(1e4, 0.3, 1.0, 20.0), "patch", 4.0, None),  # dilatancy averaged
    (MohrCoulomb(1e4, 0.3, 1.0, 30.0, 10.0), "patch", 4.0, None),
    (DruckerPrager(1e4, 0.3, 1.0, 20.0), True, 4.0, 'add dilatancy = "patch"'),
    (VonMises(1e6, 0.3, 1.0), True, 4.0, None),  # isochoric flow: B-bar relaxes it
    (VonMises(1e6, 0.3, 1.0), False, 1.0, None),  # one point per cell
    (LinearElastic(1e6, 0.3), False, 4.0, None),  # no plastic flow
    (DruckerPrager(1e4, 0.3, 1.0, 20.0), False, 4.0, "no B-bar"),
    (DruckerPrager(1e4, 0.3, 1.0, 20.0), True, 4.0, "dilation angle 20"),  # associated
    (DruckerPrager(1e4, 0.3, 1.0, 20.0, 0.0), True, 4.0, None),  # psi = 0 with B-bar
    (MohrCoulomb(1e4, 0.3, 1.0, 30.0, 10.0), True, 9.0, "dilation angle 10"),
    (MaterialSet({"footing": LinearElastic(1e7, 0.2), "soil": VonMises(1e4, 0.3, 1.0)}),
     False, 4.0, "VonMises"),
])
def test_plastic_locking_warning(material, uses_bbar, ppc, expected):
    """Plastic flow with several points per cell locks: without B-bar (measured: the slope's
    F +25 % with 2 x 2 points and psi = 0), and with B-bar when it dilates (+5.9 % on the
    slope with associated flow, docs/materials.md) unless B-bar averages the dilatancy
    ("patch")."""
    message = plastic_locking_warning(material, bool(uses_bbar), ppc, uses_bbar == "patch")
    if expected is None:
        assert message is None
    else:
        assert message is not None and expected in message, message


def test_the_solver_warns_once_of_plastic_locking(caplog):
    """A von Mises block with 2 x 2 points per cell and no B-bar: one warning as its solver
    starts; none once B-bar is on."""
    from gimpx.kinematics import BBar
    from gimpx.problems import compression_block
    from gimpx.solver import Solver

    scene = compression_block(cells=(4, 4), points_per_cell=2).scene
    with caplog.at_level(logging.WARNING, logger="gimpx"):
        Solver(scene).close()
    assert caplog.text.count("locks once the material flows") == 1, caplog.text
    caplog.clear()
    scene = compression_block(cells=(4, 4), points_per_cell=2).scene
    scene.effects.append(BBar())
    with caplog.at_level(logging.WARNING, logger="gimpx"):
        Solver(scene).close()
    assert "locks" not in caplog.text, caplog.text
