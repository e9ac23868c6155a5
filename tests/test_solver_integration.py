"""The solver reports the linear solver it used and honours PETSc options given the FEniCSx
way; TOML scenes name missing keys, clip only when asked, and warn of locking."""

import logging

import pytest

import gimpx
from gimpx._dolfinx import PETSc
from gimpx.errors import GimpxError
from gimpx.problems import self_weight_column


def test_global_options_reach_the_solver(global_options):
    global_options["gimpx_ksp_type"] = "cg"
    global_options["gimpx_pc_type"] = "jacobi"
    solver = self_weight_column(2, 4).run()
    assert solver.linear_solver["ksp_type"] == "cg"  # old: preonly (MUMPS default won)
    assert solver.linear_solver["pc_type"] == "jacobi"
    record = solver.history[-1]
    assert len(record.linear_iterations) == record.iterations
    assert all(n >= 1 for n in record.linear_iterations)


def test_misspelt_scene_option_is_refused():
    scene = self_weight_column(2, 4)
    scene.solver.petsc_options = {"ksp_tpye": "cg", "pc_type": "jacobi"}
    with pytest.raises(GimpxError, match="Did you mean 'ksp_type'"):
        scene.run()


def test_missing_nu_in_toml_names_the_key():
    data = {"grid": {"lower": [0, 0], "upper": [1, 1], "cells": [2, 2]},
            "body": [{"points_per_cell": 1, "density": 1.0}],
            "material": {"type": "linear_elastic", "E": 1e6}}
    with pytest.raises(GimpxError, match=r"\[material\] type 'linear_elastic' needs the key 'nu'"):
        gimpx.Scene.from_dict(data)


def test_clip_key_in_toml():
    body = {"points_per_cell": 1, "density": 1.0, "box": {"lower": [0, 0], "upper": [3, 1]}}
    data = {"grid": {"lower": [0, 0], "upper": [1, 1], "cells": [2, 2]}, "body": [body],
            "material": {"type": "linear_elastic", "E": 1e6, "nu": 0.0}}
    with pytest.raises(GimpxError, match="reaches outside the grid"):
        gimpx.Scene.from_dict(data)
    body["clip"] = True
    assert gimpx.Scene.from_dict(data).points.count == 4


def test_validate_warns_for_locking(caplog):
    scene = self_weight_column(2, 4)
    scene.material = gimpx.LinearElastic(1e6, 0.495)
    with caplog.at_level(logging.WARNING, logger="gimpx"):
        scene.validate()
    assert "locks volumetrically" in caplog.text and "4 points per cell" in caplog.text


def test_command_line_petsc_options_reach_the_run(tmp_path):
    """`gimpx run scene.toml -gimpx_ksp_type cg -gimpx_pc_type jacobi`: the options reach the
    KSP (summary.json names it), above the MUMPS defaults, and leave no trace afterwards."""
    import json
    from pathlib import Path

    from gimpx.cli import main

    scene = Path(gimpx.__file__).parents[1] / "demos" / "scenes" / "column_2d.toml"
    out = tmp_path / "run"
    code = main(["run", str(scene), "--out", str(out), "--steps", "1", "-gimpx_ksp_type", "cg",
                 "-gimpx_pc_type", "jacobi", "-gimpx_ksp_rtol", "1e-12"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["linear_solver"]["ksp_type"] == "cg"
    assert summary["linear_solver"]["pc_type"] == "jacobi"
    assert summary["linear_solver"]["rtol"] == pytest.approx(1e-12)
    assert summary["steps"][0]["linear_iterations"][0] > 1  # CG iterates
    assert not PETSc.Options().hasName("gimpx_ksp_type")


def test_an_unused_command_line_petsc_option_is_reported(tmp_path, capsys):
    from pathlib import Path

    from gimpx.cli import main

    scene = Path(gimpx.__file__).parents[1] / "demos" / "scenes" / "column_2d.toml"
    code = main(["run", str(scene), "--out", str(tmp_path / "run"), "--steps", "1",
                 "-gimpx_ksp_tpye", "cg"])
    assert code == 0
    err = capsys.readouterr().err
    assert "the PETSc option -gimpx_ksp_tpye was not used by the run" in err
    assert "Did you mean -gimpx_ksp_type?" in err
