"""gimpx under MPI: the same results on 1, 2 and 3 ranks, parallel output and checkpoints.

The scenes of tests/mpi_cases.py run in this process (1 rank) and under ``mpiexec -n 2`` and
``-n 3``; the particle arrays, compared by particle id (ids survive migration), must agree to
1e-10 relative. The command line runs a TOML scene on 2 ranks (PVTP pieces, one summary) and
resumes its checkpoint on 3 ranks.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
MPIEXEC = Path(sys.executable).parent / "mpiexec"
TOLERANCE = 1e-10

pytestmark = pytest.mark.skipif(not MPIEXEC.exists(),
                                reason=f"no mpiexec next to {sys.executable}")


def mpirun(n: int, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    result = subprocess.run([str(MPIEXEC), "-n", str(n), sys.executable, *args],
                            capture_output=True, text=True, timeout=timeout, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


@pytest.fixture(scope="module")
def case_results(tmp_path_factory):
    """{ranks: {case: arrays}} for 1 (this process), 2 and 3 ranks."""
    sys.path.insert(0, str(HERE))
    import mpi_cases

    out = {}
    serial = tmp_path_factory.mktemp("mpi1")
    mpi_cases.main([str(serial)])
    out[1] = serial
    for n in (2, 3):
        folder = tmp_path_factory.mktemp(f"mpi{n}")
        mpirun(n, str(HERE / "mpi_cases.py"), str(folder))
        out[n] = folder
    return {n: {case: dict(np.load(folder / f"{case}.npz")) for case in mpi_cases.CASES}
            for n, folder in out.items()}


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    scale = max(float(np.abs(a).max(initial=0.0)), 1e-300)
    return float(np.abs(a - b).max(initial=0.0)) / scale


@pytest.mark.parametrize("ranks", [2, 3])
@pytest.mark.parametrize("case", ["column_finite_strain", "plastic_block", "gradient_bar",
                                  "gradient_block", "ghost_penalty_empty_rank",
                                  "layers_geostatic", "following_platen"])
def test_same_results_on_1_2_and_3_ranks(case_results, case, ranks):
    serial, parallel = case_results[1][case], case_results[ranks][case]
    assert np.array_equal(serial["ids"], parallel["ids"])
    assert np.array_equal(serial["iterations"], parallel["iterations"])
    for key, value in serial.items():
        if key == "crossed":
            continue
        assert value.shape == parallel[key].shape, key
        assert relative_difference(value, parallel[key]) <= TOLERANCE, key


@pytest.mark.parametrize("ranks", [2, 3])
def test_iterative_solver_in_parallel(case_results, ranks):
    """CG + GAMG on 1, 2, 3 ranks (a different preconditioner per partition): the converged
    particles agree to the solver tolerances, and the stress is the column's."""
    serial, parallel = case_results[1]["column_cg_gamg"], case_results[ranks]["column_cg_gamg"]
    assert np.array_equal(serial["ids"], parallel["ids"])
    for key in ("x", "stress", "F"):
        assert relative_difference(serial[key], parallel[key]) <= 1e-8, key
    height, rho_g = 10.0, 800.0
    exact = -rho_g * (height - parallel["x0"][:, 1])
    error = np.abs(parallel["stress"][:, 1, 1] - exact).mean() / (rho_g * height)
    assert error < 0.02  # uGIMP at 16 cells (docs/theory.md: h / (4 l0) at 2 points per cell)


@pytest.mark.parametrize("ranks", [2, 3])
@pytest.mark.parametrize("case", ["column_finite_strain", "plastic_block"])
def test_particles_crossing_a_partition_keep_their_state(case_results, case, ranks):
    """Particles migrate during these large-deformation runs, and their stress, F and
    (plastic) state equal the serial run's (checked above, by id)."""
    result = case_results[ranks][case]
    assert int(result["crossed"]) > 0
    if case == "plastic_block":
        assert np.count_nonzero(result["state_eq_plastic_strain"]) > 0


def _scene_toml(folder: Path, factors: list[float]) -> Path:
    text = (HERE.parent / "demos" / "scenes" / "column_2d.toml").read_text()
    text = text.replace("steps = 2", f"factors = {factors}")
    text = text.replace('[method]\nscheme = "ugimp"',
                        '[method]\nscheme = "cpgimp"\n\n[[effects]]\ntype = "finite_strain"')
    text = text.replace("E = 1.0e6", "E = 2.0e4")
    path = folder / f"column_{len(factors)}.toml"
    path.write_text(text)
    return path


def test_cli_output_and_checkpoint_resumed_on_another_rank_count(tmp_path):
    from gimpx.io import read_particles

    short = _scene_toml(tmp_path, [0.25, 0.5])
    full = _scene_toml(tmp_path, [0.25, 0.5, 0.75, 1.0])
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    mpirun(1, "-m", "gimpx.cli", "run", str(full), "--out", str(serial))
    run = mpirun(2, "-m", "gimpx.cli", "run", str(short), "--out", str(parallel))
    assert run.stderr.count("load steps completed") == 1  # rank 0 speaks
    pieces = sorted(p.name for p in (parallel / "particles").glob("step_00002*"))
    assert pieces == ["step_00002.pvtp", "step_00002_r0.vtp", "step_00002_r1.vtp"]
    resumed = mpirun(3, "-m", "gimpx.cli", "run", str(full), "--out", str(parallel),
                     "--resume")
    assert "resuming" in resumed.stderr
    summary = json.loads((parallel / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["ranks"] == 3
    assert [s["step"] for s in summary["steps"]] == [1, 2, 3, 4]
    assert summary["points"] == json.loads((serial / "summary.json").read_text())["points"]
    pvd = (parallel / "particles.pvd").read_text()
    assert "step_00004_r2.vtp" in pvd and "step_00002_r1.vtp" in pvd  # the pieces as parts
    vtk = pytest.importorskip("vtk")  # ParaView's reader of the parallel index
    reader = vtk.vtkXMLPPolyDataReader()
    reader.SetFileName(str(parallel / "particles" / "step_00004.pvtp"))
    reader.Update()
    assert reader.GetOutput().GetNumberOfPoints() == summary["points"]
    assert reader.GetOutput().GetPointData().GetArray("stress") is not None
    a = read_particles(serial / "particles" / "step_00004.vtp")
    b = read_particles(parallel / "particles" / "step_00004.pvtp")
    order_a, order_b = np.argsort(a["id"]), np.argsort(b["id"])
    assert np.array_equal(a["id"][order_a], b["id"][order_b])
    for key in ("Points", "stress", "F", "volume"):
        assert relative_difference(a[key][order_a], b[key][order_b]) <= TOLERANCE, key


def test_errors_reach_every_rank_without_a_hang(tmp_path):
    """A bad scene fails on every rank with one message (no rank left waiting)."""
    bad = _scene_toml(tmp_path, [0.5, 1.0]).read_text().replace("nu = 0.0", "nu = 0.7")
    path = tmp_path / "bad.toml"
    path.write_text(bad)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-m", "gimpx.cli", "run",
                             str(path), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode != 0
    assert result.stderr.count("gimpx: error:") == 1 and "nu" in result.stderr


def _frictional_column(folder: Path) -> Path:
    """The column of demos/scenes/column_2d.toml with Drucker-Prager and B-bar averaging the
    dilatancy over the cells of the centres (TOML keys ``patch``, ``dilatancy``)."""
    text = (HERE.parent / "demos" / "scenes" / "column_2d.toml").read_text()
    text = text.replace('type = "linear_elastic"\nE = 1.0e6\nnu = 0.0',
                        'type = "drucker_prager"\nE = 1.0e6\nnu = 0.3\ncohesion = 500.0\n'
                        'friction_angle = 20.0')
    text += '\n[[effects]]\ntype = "bbar"\npatch = "group"\ndilatancy = "patch"\n'
    path = folder / "frictional_column.toml"
    path.write_text(text)
    return path


def test_patch_dilatancy_runs_from_toml_and_refuses_several_ranks(tmp_path):
    """The scene runs on one process (the column yields at its base: Kuhn-Tucker holds at
    the points that flowed) and is refused with one message on two ranks."""
    import gimpx

    path = _frictional_column(tmp_path)
    scene = gimpx.Scene.from_toml(path)
    solver = scene.run()
    state = solver.points.state
    assert np.any(state["eq_plastic_strain"] > 0.0)
    material = solver.material
    f = material.yield_function(solver.points.stress, state)
    assert f.max() < 1e-9 * material.cohesion
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-m", "gimpx.cli", "run",
                             str(path), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode != 0
    assert result.stderr.count("gimpx: error:") == 1
    assert "runs on one process" in result.stderr
