"""The gradient-plasticity effect in a TOML scene: its keys are the constructor's (``c``,
``modulus``); the keys of the earlier model (``form``, ``plastic_strain``) give one message
naming the fix, also on the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import gimpx
from gimpx.cli import main
from gimpx.problems import softening_bar_problem

#: the 1D softening bar of gimpx.problems.softening_bar_problem(40, gradient=True, steps=10)
#: without its weak zone; {effect} is the gradient table's extra lines
BAR = """
[grid]
lower = [0.0]
upper = [10.0]
cells = [40]

[[body]]
points_per_cell = 4
density = 0.0

[material]
type = "von_mises"
E = 1000.0
nu = 0.0
sigma_y = 1.0
hardening = -50.0

[[effects]]
type = "dirichlet"
axis = 0
position = 0.0
kind = "fixed"

[[effects]]
type = "dirichlet"
axis = 0
position = 10.0
kind = "displacement"
components = [0]
value = -0.0125
name = "end"

[[effects]]
type = "gradient_plasticity"
{effect}

[method]
scheme = "ugimp"
move_points = false

[loading]
steps = 10
"""


def scene_file(tmp_path: Path, effect: str) -> Path:
    path = tmp_path / "bar.toml"
    path.write_text(BAR.format(effect=effect))
    return path


def test_c_and_modulus_reach_the_term_and_the_run_is_the_python_one(tmp_path):
    """c and modulus from the TOML table are the term's, and the TOML bar runs as the bar of
    softening_bar_problem with the same term (sigma_y_weak = sigma_y: no weak zone) does, up
    to 0.9 of the yield stress (beyond it the uniform bar may localise anywhere): the same end
    forces and iterations."""
    term = gimpx.GradientPlasticity.from_band_width(1.0, -50.0)
    scene = gimpx.Scene.from_toml(scene_file(tmp_path, f"c = {term.c!r}\nmodulus = 700.0"))
    effect = next(e for e in scene.effects if isinstance(e, gimpx.GradientPlasticity))
    assert effect.c == term.c and effect.modulus_given == 700.0
    python = softening_bar_problem(40, gradient=True, sigma_y_weak=1.0, steps=10,
                                   modulus=700.0).scene
    for s in (scene, python):
        s.loading = gimpx.Loading(factors_=[0.36, 0.72])
    runs = [s.run() for s in (scene, python)]
    forces = [np.array([r.reactions["end"][0] for r in run.history]) for run in runs]
    np.testing.assert_allclose(forces[0], [-0.45, -0.9], rtol=1e-10)  # E u / L
    np.testing.assert_allclose(forces[0], forces[1], rtol=1e-12)
    assert [r.iterations for r in runs[0].history] == [r.iterations for r in runs[1].history]


def test_the_same_bar_from_toml_and_from_python(tmp_path):
    """The TOML table with the c of from_band_width(1, -50) and no modulus builds the term of
    softening_bar_problem(..., gradient=True): the same c, the default modulus."""
    python = next(e for e in softening_bar_problem(40, gradient=True).scene.effects
                  if isinstance(e, gimpx.GradientPlasticity))
    scene = gimpx.Scene.from_toml(scene_file(tmp_path, f"c = {python.c!r}"))
    toml = next(e for e in scene.effects if isinstance(e, gimpx.GradientPlasticity))
    assert toml.c == python.c and toml.modulus_given is None is python.modulus_given


@pytest.mark.parametrize("key, value", [("form", '"laplacian"'), ("plastic_strain", '"point"')])
def test_keys_of_the_earlier_model_give_one_clear_message(tmp_path, capsys, key, value):
    path = scene_file(tmp_path, f"c = 1.0\n{key} = {value}")
    with pytest.raises(gimpx.GimpxError, match=f"has no key '{key}' any more: .*remove the key"):
        gimpx.Scene.from_toml(path)
    code = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("gimpx: error: ") and f"'{key}'" in err
    assert "Traceback" not in err


def test_an_unknown_key_names_the_allowed_ones(tmp_path):
    with pytest.raises(gimpx.GimpxError, match="Unknown key 'width'.*Allowed keys: c, modulus"):
        gimpx.Scene.from_toml(scene_file(tmp_path, "c = 1.0\nwidth = 0.3"))
