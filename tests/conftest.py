import numpy as np
import pytest

from gimpx.problems import self_weight_column


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def rel(a, b):
    """max |a - b| relative to the largest entry of b (the kernel tests' measure)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


def sym(a):
    """The symmetric part of a stack of matrices (N, k, k)."""
    return 0.5 * (a + a.transpose(0, 2, 1))


def both(material, call):
    """The numpy and the compiled result of ``call(material)`` (its ``compiled`` flag forced
    off, then on, then back to the size policy)."""
    material.compiled = False
    reference = call(material)
    material.compiled = True
    compiled = call(material)
    material.compiled = None
    return reference, compiled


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
