import numpy as np
import pytest

from gimpx.problems import self_weight_column


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def column_scene(dim: int, cells: int, **kwargs):
    """The elastic column under self-weight (see gimpx.problems.self_weight_column)."""
    return self_weight_column(dim, cells, **kwargs)


def compressed_block_toml(cells: tuple[int, int], top_displacement: float, steps: int,
                          solver: str = "") -> str:
    """A TOML scene: a plane-strain von Mises block (hardening) on a roller base and side,
    compressed by a platen that moves down by ``top_displacement``; ``solver``: extra TOML."""
    return f"""
# plane-strain von Mises block compressed by a platen (hardening)
[grid]
lower = [0.0, 0.0]
upper = [1.0, 1.5]
cells = [{cells[0]}, {cells[1]}]

[[body]]
points_per_cell = 2
density = 0.0
box = {{ lower = [0.0, 0.0], upper = [1.0, 1.0] }}

[material]
type = "von_mises"
E = 1.0e4
nu = 0.3
sigma_y = 10.0
hardening = 100.0

[[effects]]
type = "dirichlet"
axis = 1
position = 0.0
kind = "roller"

[[effects]]
type = "dirichlet"
axis = 0
position = 0.0
kind = "roller"

[[effects]]
type = "dirichlet"
axis = 1
position = 1.0
kind = "displacement"
components = [1]
value = {-top_displacement}

[loading]
steps = {steps}
{solver}"""


@pytest.fixture
def global_options():
    """PETSc's global options database, restored after the test."""
    from gimpx._dolfinx import PETSc

    options = PETSc.Options()
    before = options.getAll()
    yield options
    for key in list(options.getAll()):
        if key not in before:
            options.delValue(key)
    for key, value in before.items():
        options[key] = value
