"""Several materials in one scene: the per-material dispatch, a two-material run against the
same run with one material, a two-layer column against its closed form, TOML, output and
checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gimpx
from gimpx.checkpoint import describe_scene, resume
from gimpx.io import point_arrays, read_vtp_arrays
from gimpx.materials.dispatch import MaterialSet, by_material, initial_state
from gimpx.problems import column_problem, strip_footing
from gimpx.terms.base import LawResponse


# -- the dispatch function ---------------------------------------------------------------------
class Scaled(gimpx.Material):
    """stress = k * strain, tangent shared (1, ...) or per point; state 'n' counts calls."""

    def __init__(self, k: float, shared: bool = True, keys: tuple = ("n",)) -> None:
        self.k, self.shared, self.keys = k, shared, keys

    def initial_state(self, n):
        return {key: np.full(n, self.k) for key in self.keys}

    def update(self, strain, state, dim):
        n = strain.shape[0]
        tangent = np.full((1 if self.shared else n, dim, dim, dim, dim), self.k)
        new = {key: state[key] + 1.0 for key in self.keys}
        return gimpx.MaterialResponse(self.k * strain, tangent, new)


def test_by_material_slices_calls_and_scatters_by_hand():
    strain = np.arange(5 * 9, dtype=float).reshape(5, 3, 3)
    index = np.array([1, 0, 1, 1, 0])
    mats = [Scaled(2.0), Scaled(3.0, shared=False, keys=("m",))]
    state = {"n": np.array([10.0, 11.0, 12.0, 13.0, 14.0]), "m": np.zeros(5)}
    seen = []

    def fn(material, strain, state, dim):
        seen.append((material.k, strain.shape[0], sorted(state)))
        r = material.update(strain, state, dim)
        return LawResponse(r.stress, r.tangent, r.state)

    out = by_material(mats, index, fn, strain, state, dim=2)
    assert seen == [(2.0, 2, ["m", "n"]), (3.0, 3, ["m", "n"])]
    k = np.array([3.0, 2.0, 3.0, 3.0, 2.0])
    assert np.array_equal(out.stress, k[:, None, None] * strain)
    assert out.tangent.shape == (5, 2, 2, 2, 2)  # the shared (1, ...) row broadcast
    assert np.array_equal(out.tangent[:, 0, 0, 0, 0], k)
    # 'n' is material 0's: its rows + 1, material 1's rows keep the committed values
    assert np.array_equal(out.state["n"], [10.0, 12.0, 12.0, 13.0, 15.0])
    assert np.array_equal(out.state["m"], [1.0, 0.0, 1.0, 1.0, 0.0])


def test_by_material_gathers_nested_results_and_extras():
    @dataclasses.dataclass
    class Inner:
        value: np.ndarray
        label: str

    def fn(material, x):
        return LawResponse(material.k * x, np.full((1, 1, 1, 1, 1), material.k), {},
                           {"inner": Inner(material.k * x[:, 0], "same")})

    x = np.arange(8.0).reshape(4, 2)
    out = by_material([Scaled(2.0), Scaled(5.0)], np.array([0, 1, 1, 0]), fn, x)
    assert np.array_equal(out.extras["inner"].value, [0.0, 10.0, 20.0, 12.0])
    assert out.extras["inner"].label == "same"
    assert out.tangent.shape == (4, 1, 1, 1, 1)


def test_by_material_with_one_material_present_is_the_plain_call():
    strain = np.ones((4, 3, 3))
    r = by_material([Scaled(2.0), Scaled(3.0)], np.ones(4, dtype=int),
                    lambda m, s: m.update(s, {"n": np.zeros(4)}, 2), strain)
    assert r.tangent.shape == (1, 2, 2, 2, 2) and np.all(r.stress == 3.0)


def test_by_material_refuses_results_it_cannot_gather():
    def fn(material, x):
        return None if material.k == 2.0 else x

    with pytest.raises(gimpx.GimpxError, match="None for some materials only"):
        by_material([Scaled(2.0), Scaled(3.0)], np.array([0, 1]), fn, np.ones((2, 3)))


def test_initial_state_of_a_set_fills_each_material_on_its_points():
    state = initial_state(MaterialSet({"a": Scaled(2.0), "b": Scaled(3.0, keys=("m",))}),
                          np.array([0, 1, 0]))
    assert np.array_equal(state["n"], [2.0, 0.0, 2.0])
    assert np.array_equal(state["m"], [0.0, 3.0, 0.0])


# -- runs ----------------------------------------------------------------------------------------
def _footing(material, index=None, finite=False, patch=None):
    problem = strip_footing(2, 2, E=1e3, settlement=0.02, steps=3)
    scene = problem.scene
    if index is not None:
        scene.points.material = index(scene.points)
    effects = [*scene.effects, gimpx.FiniteStrain()] if finite else list(scene.effects)
    if patch is not None:
        effects.append(gimpx.BBar(patch=patch))
    return dataclasses.replace(scene, material=material, effects=effects)


def _von_mises_compiled():
    vm = gimpx.VonMises(1e3, 0.3, 1.7)
    vm.compiled = True  # the compiled Hencky kernel at finite strain
    return vm


@pytest.mark.parametrize("finite", [False, True])
@pytest.mark.parametrize("make", [lambda: gimpx.MohrCoulomb(1e3, 0.3, 1.0, 20.0, 5.0),
                                  _von_mises_compiled], ids=["mohr_coulomb", "von_mises"])
def test_two_materials_equal_one_material_split_in_two(finite, make):
    """The same soil as one material, and as two named materials on interleaved points,
    gives the same run to 1e-12 (plastic points in both)."""
    one = _footing(make(), finite=finite)
    two = _footing(MaterialSet({"a": make(), "b": make()}), index=lambda p: p.ids % 2,
                   finite=finite)
    one.run()
    two.run()
    a, b = one.points, two.points
    assert np.count_nonzero(a.state["eq_plastic_strain"]) > 5
    assert np.array_equal(np.unique(b.material), [0, 1])
    for name in ("x", "stress", "strain", "F", "be"):
        scale = np.abs(getattr(a, name)).max()
        assert np.abs(getattr(a, name) - getattr(b, name)).max() <= 1e-12 * scale, name
    for key in a.state:
        scale = max(np.abs(a.state[key]).max(), 1e-300)
        assert np.abs(a.state[key] - b.state[key]).max() <= 1e-12 * scale, key


@pytest.mark.parametrize("patch", ["group", "cell"])
@pytest.mark.parametrize("make", [lambda: gimpx.MohrCoulomb(1e3, 0.3, 1.0, 20.0, 5.0),
                                  _von_mises_compiled], ids=["mohr_coulomb", "von_mises"])
def test_two_materials_with_fbar_equal_one_material_split_in_two(make, patch):
    """F-bar (finite strain with B-bar) over groups and over cells: each material's Hencky
    update runs on its own points, the average over all of them, so the split soil gives the
    one-material run to 1e-12."""
    one = _footing(make(), finite=True, patch=patch)
    two = _footing(MaterialSet({"a": make(), "b": make()}), index=lambda p: p.ids % 2,
                   finite=True, patch=patch)
    one.run()
    two.run()
    a, b = one.points, two.points
    assert np.count_nonzero(a.state["eq_plastic_strain"]) > 5
    for name in ("x", "stress", "F", "be"):
        scale = np.abs(getattr(a, name)).max()
        assert np.abs(getattr(a, name) - getattr(b, name)).max() <= 1e-12 * scale, name
    for key in a.state:
        scale = max(np.abs(a.state[key]).max(), 1e-300)
        assert np.abs(a.state[key] - b.state[key]).max() <= 1e-12 * scale, key


def test_two_material_types_with_different_state_keys_run_together():
    """Linear elastic beside von Mises (state keys of its own): with a yield stress never
    reached the run equals the all-elastic one (1e-12)."""
    elastic = gimpx.LinearElastic(1e3, 0.3)
    one = _footing(elastic)
    two = _footing(MaterialSet({"soil": gimpx.VonMises(1e3, 0.3, 1e9), "rock": elastic}),
                   index=lambda p: (p.x[:, 0] > 1.0).astype(np.int64))
    one.run()
    two.run()
    scale = np.abs(one.points.stress).max()
    assert np.abs(one.points.stress - two.points.stress).max() <= 1e-12 * scale
    assert "sigma_y0" in two.points.state and "sigma_y0" not in one.points.state


E_LOW, E_UP, RHO_LOW, RHO_UP, G, H, H1 = 1e6, 2.5e5, 100.0, 60.0, 10.0, 10.0, 4.0


def two_layer_exact(y):
    """Closed form of a column (nu = 0, rollers) of two layers on a fixed base: the lower
    E_LOW, RHO_LOW up to H1, the upper E_UP, RHO_UP up to H.

    sigma(y) = -g int_y^H rho,  u(y) = int_0^y sigma / E."""
    y = np.asarray(y, dtype=float)
    w_up = RHO_UP * G * (H - H1)

    def sigma(y):
        return np.where(y >= H1, -RHO_UP * G * (H - y), -w_up - RHO_LOW * G * (H1 - y))

    def u(y):
        low = np.minimum(y, H1)
        u_low = -(w_up * low + RHO_LOW * G * (H1 * low - 0.5 * low**2)) / E_LOW
        up = np.maximum(y - H1, 0.0)
        u_up = -RHO_UP * G * ((H - H1) * up - 0.5 * up**2) / E_UP
        return u_low + u_up

    return sigma(y), u(y)


def test_two_layer_column_against_its_closed_form():
    """Q1 elements integrate this column exactly: the nodal displacements are the exact ones
    and the stress in a cell is the exact stress at its centre, so the points (uGIMP, 2 per
    cell, inside their cells) carry the linear interpolation of the exact nodal values."""
    cells = 20
    h = H / cells
    problem = column_problem(dim=2, cells=cells, points_per_cell=2, height=H)
    scene = problem.scene
    grid = scene.grid
    low = gimpx.MaterialPoints.seed(grid, 2, RHO_LOW, box=([0, 0], [h, H1]), material=0)
    up = gimpx.MaterialPoints.seed(grid, 2, RHO_UP, box=([0, H1], [h, H]), material=1)
    scene.points = gimpx.MaterialPoints.concatenate([low, up])
    scene.material = {"lower": gimpx.LinearElastic(E_LOW, 0.0),
                      "upper": gimpx.LinearElastic(E_UP, 0.0)}
    scene.run()
    p = scene.points
    y = p.x0[:, 1]
    below = np.floor(y / h) * h
    t = (y - below) / h
    sig_centre, _ = two_layer_exact(below + 0.5 * h)
    u_lin = (1 - t) * two_layer_exact(below)[1] + t * two_layer_exact(below + h)[1]
    scale_u = abs(float(two_layer_exact(H)[1]))
    assert np.abs(p.displacement[:, 1] - u_lin).max() <= 1e-10 * scale_u
    assert np.abs(p.stress[:, 1, 1] - sig_centre).max() <= 1e-10 * RHO_LOW * G * H
    # and the layers matter: one material E_LOW would settle far less
    assert abs(float(p.displacement[:, 1].min())) > 2 * abs(float(two_layer_exact(H1)[1]))


# -- TOML, output, checkpoints --------------------------------------------------------------------
TOML = """
[grid]
lower = [0.0, 0.0]
upper = [1.0, 12.0]
cells = [1, 12]

[[body]]
points_per_cell = 2
density = 100.0
box = {{ lower = [0.0, 0.0], upper = [1.0, 4.0] }}
{body1}

[[body]]
points_per_cell = 2
density = 60.0
box = {{ lower = [0.0, 4.0], upper = [1.0, 10.0] }}
{body2}

{materials}

[[effects]]
type = "gravity"
g = [0.0, -10.0]

[[effects]]
type = "dirichlet"
axis = 0
position = 0.0
kind = "roller"

[[effects]]
type = "dirichlet"
axis = 0
position = 1.0
kind = "roller"

[[effects]]
type = "dirichlet"
axis = 1
position = 0.0
kind = "roller"

[loading]
steps = 2
"""

MATERIALS = """
[materials.rock]
type = "linear_elastic"
E = 1.0e6
nu = 0.0

[materials.clay]
type = "linear_elastic"
E = 2.5e5
nu = 0.0
"""


def toml_scene(tmp_path, body1='material = "rock"', body2='material = "clay"',
               materials=MATERIALS):
    path = tmp_path / "layers.toml"
    path.write_text(TOML.format(body1=body1, body2=body2, materials=materials))
    return gimpx.Scene.from_toml(path)


def test_toml_materials_tables_and_the_material_point_array(tmp_path):
    scene = toml_scene(tmp_path)
    assert isinstance(scene.material, MaterialSet) and scene.material.names == ["rock", "clay"]
    scene.run(tmp_path / "out")
    p = scene.points
    assert np.array_equal(p.material, (p.x0[:, 1] > 4.0).astype(int))
    arrays = read_vtp_arrays(sorted((tmp_path / "out").rglob("*.vtp"))[-1])
    assert np.array_equal(arrays["material"], point_arrays(p)["material"])
    _, u = two_layer_exact(10.0)
    top = p.x0[:, 1].argmax()
    assert abs(p.displacement[top, 1] - u) < 0.01 * abs(u)  # top point: h/4 below y = 10


@pytest.mark.parametrize("body1, body2, materials, message", [
    ('material = "rok"', 'material = "clay"', MATERIALS, "Did you mean 'rock'"),
    ("", 'material = "clay"', MATERIALS, "has no material, and the scene has several"),
    ('material = "rock"', "", '[material]\ntype = "linear_elastic"\nE = 1.0\nnu = 0.0',
     "single \\[material\\] table"),
    ("", "", MATERIALS + '[material]\ntype = "linear_elastic"\nE = 1.0\nnu = 0.0',
     "both a \\[material\\] table and"),
    ("", "", "", "needs a \\[material\\] table"),
    ("", "", "[materials]\nrock = 1", "one table per material"),
    ('material = "rock"', 'material = "clay"',
     MATERIALS.replace("E = 2.5e5", "E = -1.0"), "material 'clay'"),
])
def test_bad_material_input_gives_one_clear_error(tmp_path, body1, body2, materials, message):
    with pytest.raises(gimpx.GimpxError, match=message):
        toml_scene(tmp_path, body1, body2, materials).validate()


def test_a_point_index_beyond_the_materials_is_refused():
    scene = column_problem(dim=2, cells=4).scene
    scene.points.material[:] = 1
    with pytest.raises(gimpx.GimpxError, match="material index 1, but the scene has 1"):
        scene.validate()


def test_one_material_table_in_materials_needs_no_body_name(tmp_path):
    scene = toml_scene(tmp_path, "", "", "[materials.soil]\ntype = \"linear_elastic\"\n"
                                        "E = 1.0e6\nnu = 0.0")
    assert np.all(scene.points.material == 0)
    scene.validate()


class Stop(Exception):
    pass


def test_resume_restores_the_materials_and_refuses_a_changed_one(tmp_path):
    def progress(record, n):
        if record.step == 1:
            raise Stop

    full = toml_scene(tmp_path)
    full.run(tmp_path / "full")
    cut = toml_scene(tmp_path)
    with pytest.raises(Stop):
        cut.run(tmp_path / "cut", progress=progress)
    again = toml_scene(tmp_path)
    solver = resume(again, tmp_path / "cut")
    assert np.array_equal(solver.points.material, full.points.material)
    solver.run()
    assert np.abs(solver.points.stress - full.points.stress).max() <= 1e-12 * 600.0
    description = describe_scene(again.validate())
    assert description["material.materials.clay.E"] == 2.5e5
    changed = toml_scene(tmp_path, materials=MATERIALS.replace("E = 2.5e5", "E = 3.0e5"))
    with pytest.raises(gimpx.GimpxError, match="material.materials.clay.E 250000.0 -> 300000.0"):
        resume(changed, tmp_path / "cut")
    # every point (10 cells x 2 x 2) gets the other material
    swapped = toml_scene(tmp_path, body1='material = "clay"', body2='material = "rock"')
    with pytest.raises(gimpx.GimpxError, match="the material of 40 point"):
        resume(swapped, tmp_path / "cut")
