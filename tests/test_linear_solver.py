"""The PETSc linear solver: option precedence, unused options, description, iteration count."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gimpx._dolfinx import MPI, PETSc
from gimpx.errors import GimpxError
from gimpx.solver.linear import (
    command_line_options,
    create_ksp,
    describe_ksp,
    iteration_count,
    solve,
)

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("global_options")  # every test restores the database


def gimpx_options(options) -> dict:
    return {k: v for k, v in options.getAll().items() if k.startswith("gimpx_")}


def diagonal_matrix(values) -> PETSc.Mat:
    n = len(values)
    matrix = PETSc.Mat().createAIJ([n, n], nnz=1, comm=MPI.COMM_SELF)
    for i, v in enumerate(values):
        matrix.setValue(i, i, v)
    matrix.assemble()
    return matrix


def spd_solve(ksp, matrix, rhs_values):
    ksp.setOperators(matrix)
    rhs = matrix.createVecLeft()
    rhs.setArray(np.asarray(rhs_values, dtype=float))
    x = matrix.createVecRight()
    iterations = solve(ksp, rhs, x)
    return iterations, x.getArray().copy()


# -- precedence ------------------------------------------------------------------------------
def test_defaults_are_mumps_lu():
    ksp = create_ksp(MPI.COMM_SELF, {})
    assert describe_ksp(ksp) == {"ksp_type": "preonly", "pc_type": "lu",
                                 "factor_solver_type": "mumps", "choice": "default MUMPS LU"}


def test_global_option_reaches_the_ksp_and_survives_the_defaults(global_options):
    global_options["gimpx_ksp_type"] = "cg"
    ksp = create_ksp(MPI.COMM_SELF, {})
    assert ksp.getType() == "cg"  # the preonly default does not replace it
    assert ksp.getPC().getType() == "lu"  # the other defaults still apply
    assert gimpx_options(global_options) == {"gimpx_ksp_type": "cg"}  # the user's stays


def test_global_pc_type_drops_the_direct_solver_defaults(global_options):
    global_options["gimpx_pc_type"] = "jacobi"
    ksp = create_ksp(MPI.COMM_SELF, {})
    assert ksp.getPC().getType() == "jacobi"
    assert ksp.getType() == "gmres"  # PETSc's default, not preonly
    assert gimpx_options(global_options) == {"gimpx_pc_type": "jacobi"}


def test_scene_options_override_the_defaults_and_leave_the_database(global_options):
    ksp = create_ksp(MPI.COMM_SELF, {"pc_factor_mat_solver_type": "petsc"})
    assert describe_ksp(ksp) == {"ksp_type": "preonly", "pc_type": "lu",
                                 "factor_solver_type": "petsc", "choice": "default MUMPS LU"}
    ksp = create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "jacobi"})
    assert (ksp.getType(), ksp.getPC().getType()) == ("cg", "jacobi")
    assert gimpx_options(global_options) == {}


def test_command_line_overrides_the_scene(global_options):
    global_options["gimpx_ksp_type"] = "gmres"
    global_options["gimpx_ksp_rtol"] = "1e-4"
    ksp = create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-9,
                                     "ksp_max_it": 33})
    assert describe_ksp(ksp) == {"ksp_type": "gmres", "pc_type": "jacobi", "rtol": 1e-4,
                                 "atol": 1e-50, "max_it": 33,
                                 "choice": "the user's options (pc_type set)"}
    assert gimpx_options(global_options) == {"gimpx_ksp_type": "gmres",
                                             "gimpx_ksp_rtol": "1e-4"}


def test_command_line_options_are_parsed():
    argv = ["prog.py", "scene.toml", "-gimpx_ksp_type", "cg", "-gimpx_ksp_monitor",
            "-gimpx_ksp_atol", "-1e-3", "-other_option", "3", "-gimpx_pc_type", "gamg"]
    assert command_line_options(argv) == {"gimpx_ksp_type": "cg", "gimpx_ksp_monitor": "",
                                          "gimpx_ksp_atol": "-1e-3", "gimpx_pc_type": "gamg"}


def test_real_command_line_reaches_the_ksp(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(
        "import json\n"
        "from gimpx._dolfinx import MPI\n"
        "from gimpx.solver.linear import create_ksp, describe_ksp\n"
        "ksp = create_ksp(MPI.COMM_SELF, {'ksp_type': 'gmres', 'ksp_rtol': 1e-9})\n"
        "print(json.dumps(describe_ksp(ksp)))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, str(script), "-gimpx_ksp_type", "cg",
                          "-gimpx_pc_type", "gamg"], capture_output=True, text=True, env=env,
                         timeout=120, check=True)
    assert json.loads(run.stdout.strip().splitlines()[-1]) == {
        "ksp_type": "cg", "pc_type": "gamg", "rtol": 1e-9, "atol": 1e-50, "max_it": 10000,
        "choice": "the user's options (pc_type set)"}


# -- unused and unknown options ------------------------------------------------------------------
def test_misspelt_key_is_one_error_with_the_close_match(global_options):
    with pytest.raises(GimpxError, match=r"'ksp_tpye'.*Did you mean 'ksp_type'\?") as info:
        create_ksp(MPI.COMM_SELF, {"ksp_tpye": "cg", "pc_type": "jacobi"})
    assert "ksp_type gmres, pc_type jacobi" in str(info.value)
    assert gimpx_options(global_options) == {}


def test_option_of_another_solver_type_is_reported():
    with pytest.raises(GimpxError, match="'ksp_gmres_restart' was not used"):
        create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "none", "ksp_gmres_restart": 5})


def test_unknown_solver_type_has_a_suggestion():
    with pytest.raises(GimpxError, match=r"unknown ksp_type 'cgg'\. Did you mean 'cg'\?"):
        create_ksp(MPI.COMM_SELF, {"ksp_type": "cgg"})
    with pytest.raises(GimpxError, match=r"unknown pc_type '3'"):
        create_ksp(MPI.COMM_SELF, {"pc_type": 3})


def test_bad_value_and_prefixed_key_are_refused():
    with pytest.raises(GimpxError, match="value of 'ksp_rtol' must be a string, number"):
        create_ksp(MPI.COMM_SELF, {"ksp_rtol": [1e-8]})
    with pytest.raises(GimpxError, match="without the prefix 'gimpx_'"):
        create_ksp(MPI.COMM_SELF, {"gimpx_ksp_type": "cg"})


def test_factor_option_reaches_mumps(global_options):
    ksp = create_ksp(MPI.COMM_SELF, {"mat_mumps_icntl_14": 55})
    assert gimpx_options(global_options) == {}
    for _ in range(2):  # a new operator is factored again, with the option
        iterations, x = spd_solve(ksp, diagonal_matrix([2.0, 4.0, 5.0]), [1.0, 1.0, 1.0])
        assert ksp.getPC().getFactorMatrix().getMumpsIcntl(14) == 55  # MUMPS default: 20
        assert gimpx_options(global_options) == {}
    assert iterations == 1
    assert np.allclose(x, [0.5, 0.25, 0.2])


def test_misspelt_factor_option_is_reported_after_the_first_solve(global_options):
    ksp = create_ksp(MPI.COMM_SELF, {"mat_mumsp_icntl_14": 55})
    with pytest.raises(GimpxError, match=r"'mat_mumsp_icntl_14'.*first solve.*"
                                         r"Did you mean 'mat_mumps_icntl_14'\?"):
        spd_solve(ksp, diagonal_matrix([2.0, 4.0]), [1.0, 1.0])
    assert gimpx_options(global_options) == {}


# -- description and iterations ----------------------------------------------------------------
def test_describe_cg_gamg():
    ksp = create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-7,
                                     "ksp_max_it": 50})
    assert describe_ksp(ksp) == {"ksp_type": "cg", "pc_type": "gamg", "rtol": 1e-7,
                                 "atol": 1e-50, "max_it": 50,
                                 "choice": "the user's options (pc_type set)"}


def test_cg_iterations_equal_the_number_of_distinct_eigenvalues():
    """Unpreconditioned CG ends in k steps on an SPD matrix with k distinct eigenvalues."""
    ksp = create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "none", "ksp_rtol": 1e-12,
                                     "ksp_atol": 0.0})
    values = [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
    iterations, x = spd_solve(ksp, diagonal_matrix(values), np.ones(6))
    assert iterations == 3 == iteration_count(ksp)
    assert np.allclose(x, 1.0 / np.array(values), rtol=1e-10)


def test_2x2_spd_solve_takes_two_cg_iterations():
    ksp = create_ksp(MPI.COMM_SELF, {"ksp_type": "cg", "pc_type": "none", "ksp_rtol": 1e-12})
    matrix = PETSc.Mat().createDense([2, 2], array=np.array([[4.0, 1.0], [1.0, 3.0]]),
                                     comm=MPI.COMM_SELF)
    matrix.assemble()
    iterations, x = spd_solve(ksp, matrix, [1.0, 2.0])
    assert iterations == 2
    assert np.allclose(x, [1.0 / 11.0, 7.0 / 11.0])  # Cramer's rule
