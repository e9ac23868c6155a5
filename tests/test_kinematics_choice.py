"""The kinematics is a strategy the scene chooses: ``kinematics = "hencky"`` is the same run
as the ``finite_strain`` effect; conflicting or unknown choices are refused."""

import numpy as np
import pytest

import gimpx
from gimpx.problems import self_weight_column


def column(**kwargs):
    scene = self_weight_column(2, 4, E=1e4, steps=3)
    for key, value in kwargs.items():
        setattr(scene, key, value)
    return scene


def test_hencky_by_name_equals_the_finite_strain_effect():
    by_name = column(kinematics="hencky").run()
    by_effect = self_weight_column(2, 4, E=1e4, steps=3)
    by_effect.effects.append(gimpx.FiniteStrain())
    by_effect = by_effect.run()
    assert by_name.scene.finite_strain and by_effect.scene.finite_strain
    np.testing.assert_array_equal(by_name.points.stress, by_effect.points.stress)
    small = column().run()
    assert not small.scene.finite_strain
    assert np.abs(small.points.stress - by_name.points.stress).max() > 0.0  # it is different


def test_unknown_or_conflicting_kinematics_are_refused():
    with pytest.raises(gimpx.GimpxError, match="unknown kinematics 'large'"):
        column(kinematics="large").validate()
    scene = column(kinematics="small")
    scene.effects.append(gimpx.FiniteStrain())
    with pytest.raises(gimpx.GimpxError, match="two kinematics"):
        scene.validate()


def test_toml_method_kinematics():
    table = {
        "grid": {"lower": [0, 0], "upper": [1, 2], "cells": [2, 4]},
        "body": [{"points_per_cell": 2, "density": 1.0}],
        "material": {"type": "linear_elastic", "E": 1e3, "nu": 0.2},
        "effects": [{"type": "dirichlet", "axis": 1, "position": 0.0, "kind": "fixed",
                     "name": "base"}],
        "method": {"kinematics": "hencky"},
    }
    scene = gimpx.Scene.from_dict(table)
    run = scene.validate()
    assert run.finite_strain and run.reaction_labels[0][0] == "base"
