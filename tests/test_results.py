"""The output directory read back: PVD series with unique step times that PyVista reads in
serial and under MPI, grid fields as VTU/PVTU, reactions.csv, gimpx.results.read_results,
load curves, and a resumed run whose series continue."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from gimpx.checkpoint import resume
from gimpx.errors import GimpxError
from gimpx.io import OutputWriter
from gimpx.problems import self_weight_column
from gimpx.results import read_reactions_csv, read_results
from gimpx.solver import Solver

pyvista = pytest.importorskip("pyvista")

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
MPIEXEC = Path(sys.executable).parent / "mpiexec"
FACTORS = [0.5, 1.0, 0.5, 1.0]  # loading, unloading, reloading: load factors repeat


class Stop(Exception):
    """Raised from a progress callback to interrupt a run after a chosen step."""


def stop(record, n_steps):
    """A progress callback that stops a run after its first step."""
    raise Stop


def column(dim: int = 2, cells: int = 4):
    """A stiff elastic column (nearly linear: displacements ~1e-7 of its height)."""
    scene = self_weight_column(dim, cells, E=1e9)
    scene.loading.factors_ = list(FACTORS)
    return scene


def run_recording(scene, out: Path, stop_after: int | None = None):
    """Run ``scene`` with output to ``out``; returns the solver and a copy of the grid
    increment (local nodes, dim) after every step."""
    scene.validate()
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    increments: list[np.ndarray] = []

    def progress(record, n_steps):
        increments.append(solver.increment.x.array.reshape(-1, scene.grid.dim).copy())
        if record.step == stop_after:
            raise Stop

    solver = Solver(scene, writer=writer, progress=progress)
    try:
        solver.run()
    finally:
        writer.close(solver)
    return solver, increments


@pytest.fixture(scope="module")
def column_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("column") / "out"
    solver, increments = run_recording(column(), out)
    return out, solver, increments


def _pvd_times(path: Path) -> list[float]:
    return [float(d.get("timestep")) for d in ET.parse(path).getroot().iter("DataSet")]


def _by_coordinates(grid, points: np.ndarray) -> np.ndarray:
    """The local node of the grid at each of ``points`` (n, 3) (exact lattice match)."""
    node_x = grid.space.tabulate_dof_coordinates()[:, : grid.dim]
    key = lambda x: tuple(np.rint((x - grid.lower) / grid.spacing).astype(int))  # noqa: E731
    index = {key(x): i for i, x in enumerate(node_x)}
    return np.array([index[key(p[: grid.dim])] for p in points])


# -- 1. the PVD series ---------------------------------------------------------------------------
def test_every_step_of_a_load_unload_cycle_is_reachable_in_pyvista(column_run):
    out, solver, _ = column_run
    assert _pvd_times(out / "particles.pvd") == [1.0, 2.0, 3.0, 4.0]
    reader = pyvista.PVDReader(out / "particles.pvd")
    assert reader.time_values == [1.0, 2.0, 3.0, 4.0]
    for k, t in enumerate(reader.time_values, start=1):
        reader.set_active_time_value(t)
        block = reader.read()[0]
        assert int(block.field_data["step"][0]) == k
        assert float(block.field_data["load_factor"][0]) == FACTORS[k - 1]
        assert float(block.field_data["path"][0]) == FACTORS[k - 1]
        # sigma_yy = -lambda rho g (l0 - Y) at the centre Y of the point's cell (Q1 elements
        # have the exact nodal displacement of this 1D problem, so the exact cell-mean
        # strain; moving points change it by ~u/l0 ~ 1e-6)
        h = 2.5
        centre = (np.floor(np.asarray(block.point_data["X0"])[:, 1] / h) + 0.5) * h
        exact = -FACTORS[k - 1] * 80.0 * 10.0 * (10.0 - centre)
        stress_yy = np.asarray(block.point_data["stress"])[:, 4]
        assert np.abs(stress_yy - exact).max() <= 1e-5 * np.abs(exact).max()


# -- 3. grid fields ------------------------------------------------------------------------------
def test_grid_files_hold_the_solver_increment_and_its_running_sum(column_run):
    out, solver, increments = column_run
    grid = solver.grid
    reader = pyvista.PVDReader(out / "grid.pvd")
    assert reader.time_values == [1.0, 2.0, 3.0, 4.0]
    total = np.zeros_like(increments[0])
    for k, increment in enumerate(increments, start=1):
        mesh = pyvista.read(out / "grid" / f"step_{k:05d}.vtu")
        assert mesh.n_cells == int(np.prod(grid.cells))
        assert set(mesh.celltypes) == {pyvista.CellType.QUAD}
        # every quad has its corners in cyclic order: area h^2, not a bow tie
        areas = mesh.compute_cell_sizes(length=False, volume=False)["Area"]
        np.testing.assert_allclose(np.abs(areas), np.prod(grid.spacing), rtol=1e-12)
        nodes = _by_coordinates(grid, np.asarray(mesh.points))
        assert sorted(nodes) == list(range(grid.space.dofmap.index_map.size_local))
        written = np.asarray(mesh.point_data["displacement_increment"])
        np.testing.assert_array_equal(written[:, :2], increment[nodes])
        np.testing.assert_array_equal(written[:, 2], 0.0)
        total = total + increment
        np.testing.assert_allclose(np.asarray(mesh.point_data["total_displacement"])[:, :2],
                                   total[nodes], rtol=0, atol=1e-15 * np.abs(total).max())
        assert float(mesh.field_data["load_factor"][0]) == FACTORS[k - 1]
    # nearly linear: loading to 1 and back to 0.5 and to 1 again moves the grid as far as the
    # first loading to 1 did, which is twice the first loading to 0.5
    after_2 = increments[0] + increments[1]
    scale = np.abs(after_2).max()
    assert scale > 0
    assert np.abs(total - after_2).max() <= 1e-5 * scale
    assert np.abs(after_2 - 2.0 * increments[0]).max() <= 1e-5 * scale


@pytest.mark.parametrize("dim", [1, 3])
def test_lines_and_hexahedra_are_valid_cells(tmp_path, dim):
    scene = self_weight_column(dim, 2, E=1e9)
    solver, increments = run_recording(scene, tmp_path / "out")
    mesh = pyvista.read(tmp_path / "out" / "grid" / "step_00001.vtu")
    cell, size = {1: (pyvista.CellType.LINE, "Length"),
                  3: (pyvista.CellType.HEXAHEDRON, "Volume")}[dim]
    assert set(mesh.celltypes) == {cell}
    sizes = mesh.compute_cell_sizes(length=dim == 1, area=False, volume=dim == 3)[size]
    np.testing.assert_allclose(sizes, np.prod(solver.grid.spacing), rtol=1e-12)
    nodes = _by_coordinates(solver.grid, np.asarray(mesh.points))
    np.testing.assert_array_equal(np.asarray(mesh.point_data["displacement_increment"])[:, :dim],
                                  increments[0][nodes])


def test_a_cut_step_takes_the_solvers_step_increment(tmp_path):
    from gimpx.solver import StepRecord

    scene = column()
    scene.output.directory = str(tmp_path / "out")
    writer = OutputWriter(scene)
    solver = Solver(scene)
    solver.increment.x.array[:] = 1.0  # the last sub-step's
    solver.history = [StepRecord(1, 0.5, 3, [], 1, 0.0, 0)]  # one cut: two sub-steps
    solver.step_increment.x.array[:] = 3.0  # the sum over the sub-steps
    np.testing.assert_array_equal(writer._increment(solver), 3.0)


def test_total_displacement_counts_the_steps_not_written(tmp_path):
    scene = column()
    scene.output.every = 2
    solver, increments = run_recording(scene, tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out" / "grid").iterdir()) == [
        "step_00002.vtu", "step_00004.vtu"]
    results = read_results(tmp_path / "out")
    assert [s.step for s in results] == [2, 4] and [s.time for s in results] == [2.0, 4.0]
    mesh = pyvista.read(tmp_path / "out" / "grid" / "step_00004.vtu")
    nodes = _by_coordinates(solver.grid, np.asarray(mesh.points))
    total = sum(increments)
    np.testing.assert_allclose(np.asarray(mesh.point_data["total_displacement"])[:, :2],
                               total[nodes], rtol=0, atol=1e-15 * np.abs(total).max())
    assert len(read_reactions_csv(tmp_path / "out")["step"]) == 4  # every step


def test_a_piece_without_points_reads_back(tmp_path):
    from gimpx.io import point_arrays, write_pvd, write_vtp
    from gimpx.points import MaterialPoints

    pts = MaterialPoints(x=[[0.25, 0.5], [0.75, 0.5]], half_width=0.25, volume=0.25, mass=1.0)
    arrays = point_arrays(pts)
    (tmp_path / "particles").mkdir()
    write_vtp(tmp_path / "particles" / "step_00001_r0.vtp", pts.x, arrays,
              {"step": 1, "load_factor": 0.5, "path": 0.5})
    write_vtp(tmp_path / "particles" / "step_00001_r1.vtp", pts.x[:0],
              {k: v[:0] for k, v in arrays.items()}, {"step": 1, "load_factor": 0.5, "path": 0.5})
    write_pvd(tmp_path / "particles.pvd", [(1.0, "particles/step_00001_r0.vtp"),
                                           (1.0, "particles/step_00001_r1.vtp")])
    blocks = pyvista.PVDReader(tmp_path / "particles.pvd").read()
    assert [b.n_points for b in blocks] == [2, 0]
    step = read_results(tmp_path)[0]
    assert step.load_factor == 0.5 and step.points["stress"].shape == (2, 9)
    np.testing.assert_array_equal(step.points["Points"][:, :2], pts.x)


# -- 4. reactions.csv and the load curve ---------------------------------------------------------
def test_reactions_csv_has_every_step_of_the_history(column_run):
    out, solver, _ = column_run
    with open(out / "reactions.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    names = list(solver.history[0].reactions)
    assert names == ["roller_x=0", "roller_x=2.5", "roller_y=0"]  # kind, axis, position
    assert rows[0] == ["step", "load_factor", "path"] + [f"{n}_{a}" for n in names
                                                         for a in "xy"]
    assert len(rows) == 1 + len(FACTORS)
    for row, record in zip(rows[1:], solver.history, strict=True):
        assert int(row[0]) == record.step and float(row[1]) == record.load_factor
        assert float(row[2]) == record.path
        expected = [f for n in names for f in record.reactions[n]]
        assert [float(v) for v in row[3:]] == expected
    table = read_reactions_csv(out)
    np.testing.assert_array_equal(table["load_factor"], FACTORS)


def test_load_curve_png_and_bad_names(column_run, tmp_path):
    from matplotlib.image import imread

    from gimpx.plot import load_curve, plot_load_curve

    out, solver, _ = column_run
    xs, ys = load_curve(out, "roller_y=0", "y")
    np.testing.assert_array_equal(xs, FACTORS)
    np.testing.assert_array_equal(ys, [r.reactions["roller_y=0"][1] for r in solver.history])
    xs, _ = load_curve(read_results(out), "roller_y=0", 1, x="step")
    np.testing.assert_array_equal(xs, [1, 2, 3, 4])
    png = plot_load_curve(out, "roller_y=0", "y", png=tmp_path / "curve.png")
    image = imread(png)
    assert image.shape[:2] == (450, 600) and image[..., :3].std() > 0.01
    for args, message in (
        (("nope", "y"), "unknown reaction 'nope'; this run has: roller_x=0, roller_x=2.5"),
        (("roller_y=0", "z"), "unknown component 'z'; use one of x, y"),
    ):
        with pytest.raises(GimpxError, match=message):
            load_curve(out, *args)
    with pytest.raises(GimpxError, match="unknown x 'time'; choose a column"):
        load_curve(out, "roller_y=0", "y", x="time")
    with pytest.raises(GimpxError, match="no reactions table at"):
        load_curve(tmp_path, "roller_y=0")


# -- 2. read_results -----------------------------------------------------------------------------
def test_read_results_gives_every_step_with_its_particles_and_reactions(column_run):
    out, solver, _ = column_run
    results = read_results(out)
    assert len(results) == 4
    assert [s.step for s in results] == [1, 2, 3, 4]
    assert [s.load_factor for s in results] == FACTORS
    assert [s.time for s in results] == [1.0, 2.0, 3.0, 4.0]
    last = results[-1]
    order = np.argsort(last.points["id"])
    np.testing.assert_array_equal(last.points["id"][order], np.sort(solver.points.ids))
    np.testing.assert_array_equal(last.points["Points"][order, :2],
                                  solver.points.x[np.argsort(solver.points.ids)])
    for step, record in zip(results, solver.history, strict=True):
        assert step.reactions.keys() == record.reactions.keys()
        for name, force in record.reactions.items():
            np.testing.assert_array_equal(step.reactions[name], force)
    np.testing.assert_array_equal(results.reactions("roller_y=0"),
                                  [r.reactions["roller_y=0"] for r in solver.history])
    poly = last.polydata()
    assert poly.n_points == solver.points.count and "stress" in poly.point_data
    assert last.grid["total_displacement"].shape == (int(np.prod(solver.grid.cells + 1)), 3)
    assert results.at_step(3) is results[2]
    with pytest.raises(GimpxError, match="step 7 was not written; written steps: 1, 2, 3, 4"):
        results.at_step(7)
    with pytest.raises(GimpxError, match="unknown reaction 'top'"):
        results.reactions("top")


def test_read_results_of_a_folder_that_is_no_output(tmp_path):
    with pytest.raises(GimpxError, match="does not exist; give the output directory"):
        read_results(tmp_path / "missing")
    with pytest.raises(GimpxError, match="has no particles.pvd; give the output directory"):
        read_results(tmp_path)
    (tmp_path / "particles.pvd").write_text("<VTKFile")
    with pytest.raises(GimpxError, match="cannot read the PVD series"):
        read_results(tmp_path)


# -- 5. a resumed run ----------------------------------------------------------------------------
def test_resumed_run_continues_both_series_and_the_total_displacement(column_run, tmp_path):
    reference, _, _ = column_run
    out = tmp_path / "out"
    with pytest.raises(Stop):
        run_recording(column(), out, stop_after=2)
    saved = tmp_path / "checkpoint_after_2"
    shutil.copytree(out / "checkpoint", saved)
    # go on to step 3, then fall back to the checkpoint of step 2: the files of step 3 were
    # written after the checkpoint the run resumes from
    scene = column()
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    solver = resume(scene, out, writer=writer, progress=stop)
    with pytest.raises(Stop):
        solver.run()
    writer.close(solver)
    assert (out / "grid" / "step_00003.vtu").is_file()
    shutil.rmtree(out / "checkpoint")
    shutil.copytree(saved, out / "checkpoint")
    (out / "grid" / "step_00003.vtu.tmp").write_text("half")

    scene = column()
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    solver = resume(scene, out, writer=writer)
    assert _pvd_times(out / "grid.pvd") == [1.0, 2.0]
    assert _pvd_times(out / "particles.pvd") == [1.0, 2.0]
    assert sorted(p.name for p in (out / "grid").iterdir()) == ["step_00001.vtu",
                                                                 "step_00002.vtu"]
    assert len(read_reactions_csv(out)["step"]) == 2
    solver.run()
    writer.close(solver)

    for series in ("particles.pvd", "grid.pvd"):
        assert pyvista.PVDReader(out / series).time_values == [1.0, 2.0, 3.0, 4.0]
    mine, theirs = read_results(out), read_results(reference)
    assert [s.load_factor for s in mine] == FACTORS
    for a, b in zip(mine, theirs, strict=True):
        for name in ("displacement_increment", "total_displacement"):
            scale = np.abs(b.grid[name]).max()
            assert np.abs(a.grid[name] - b.grid[name]).max() <= 1e-12 * scale, name
    np.testing.assert_allclose(read_reactions_csv(out)["roller_y=0_y"],
                               read_reactions_csv(reference)["roller_y=0_y"], rtol=1e-12)


def test_resume_without_a_grid_file_counts_the_total_from_the_checkpoint(tmp_path, caplog):
    out = tmp_path / "out"
    scene = column()
    scene.output.grid_fields = False
    with pytest.raises(Stop):
        run_recording(scene, out, stop_after=2)
    assert not (out / "grid.pvd").exists()
    scene = column()
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    with caplog.at_level("WARNING", logger="gimpx"):
        solver = resume(scene, out, writer=writer)
    assert "no grid file of step 2; the grid's total_displacement" in caplog.text
    increments = []
    solver.progress = lambda r, n: increments.append(
        solver.increment.x.array.reshape(-1, 2).copy())
    solver.run()
    writer.close(solver)
    assert _pvd_times(out / "grid.pvd") == [3.0, 4.0]
    mesh = pyvista.read(out / "grid" / "step_00004.vtu")
    nodes = _by_coordinates(solver.grid, np.asarray(mesh.points))
    total = increments[0] + increments[1]
    np.testing.assert_allclose(np.asarray(mesh.point_data["total_displacement"])[:, :2],
                               total[nodes], rtol=0, atol=1e-15 * np.abs(total).max())


# -- under MPI -----------------------------------------------------------------------------------
def _mpirun(n: int, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
           "PYTHONPATH": str(REPO)}
    command = [str(MPIEXEC), "-n", str(n), sys.executable, *args] if n > 1 else \
        [sys.executable, *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env,
                            cwd=REPO)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def _column_toml(folder: Path, factors: list[float]) -> Path:
    text = (REPO / "demos" / "scenes" / "column_2d.toml").read_text()
    path = folder / f"column_{len(factors)}.toml"
    path.write_text(text.replace("steps = 2", f"factors = {factors}"))
    return path


@pytest.mark.skipif(not MPIEXEC.exists(), reason=f"no mpiexec next to {sys.executable}")
def test_mpi_series_read_in_pyvista_and_resume_on_another_rank_count(tmp_path):
    full = _column_toml(tmp_path, FACTORS)
    short = _column_toml(tmp_path, FACTORS[:2])
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    _mpirun(1, "-m", "gimpx.cli", "run", str(full), "--out", str(serial))
    _mpirun(2, "-m", "gimpx.cli", "run", str(short), "--out", str(parallel))
    _mpirun(3, "-m", "gimpx.cli", "run", str(full), "--out", str(parallel), "--resume")

    n_points = read_results(serial).summary["points"]
    reader = pyvista.PVDReader(parallel / "particles.pvd")
    assert reader.time_values == [1.0, 2.0, 3.0, 4.0]
    for k, t in enumerate(reader.time_values, start=1):
        reader.set_active_time_value(t)
        blocks = reader.read()
        assert len(blocks) == (2 if k <= 2 else 3)  # one piece per rank of the run
        assert sum(b.n_points for b in blocks) == n_points
        assert all(float(b.field_data["load_factor"][0]) == FACTORS[k - 1] for b in blocks)
    assert pyvista.PVDReader(parallel / "grid.pvd").time_values == [1.0, 2.0, 3.0, 4.0]
    pvtu = pyvista.read(parallel / "grid" / "step_00004.pvtu")
    assert pvtu.n_cells == 12

    mine, theirs = read_results(parallel), read_results(serial)
    assert [s.load_factor for s in mine] == FACTORS
    for a, b in zip(mine, theirs, strict=True):
        ia, ib = np.argsort(a.points["id"]), np.argsort(b.points["id"])
        np.testing.assert_array_equal(a.points["id"][ia], b.points["id"][ib])
        for name in ("Points", "stress"):
            scale = np.abs(b.points[name]).max()
            assert np.abs(a.points[name][ia] - b.points[name][ib]).max() <= 1e-10 * scale
        np.testing.assert_array_equal(a.grid["lattice"], b.grid["lattice"])
        for name in ("displacement_increment", "total_displacement"):
            scale = np.abs(b.grid[name]).max()
            assert np.abs(a.grid[name] - b.grid[name]).max() <= 1e-10 * scale, name
    np.testing.assert_allclose(read_reactions_csv(parallel)["roller_y=0_y"],
                               read_reactions_csv(serial)["roller_y=0_y"], rtol=1e-10)
