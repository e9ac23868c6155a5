"""Output: particles and grid fields as VTK XML files with PVD series, ``reactions.csv`` and
``summary.json`` (per-step load factor, residuals, iterations, wall time; totals).

Layout of an output directory (``docs/outputs.md``)::

    particles.pvd                the particle series, one entry per written step
    particles/step_NNNNN.vtp     the particles after step NNNNN (serial)
    grid.pvd                     the grid series (``output.grid_fields``)
    grid/step_NNNNN.vtu          the grid nodes: displacement_increment, total_displacement
    reactions.csv                step, load_factor, path, NAME_x, NAME_y, ... of every step
    summary.json                 the run: every step's record, timings, machine

The PVD ``timestep`` of an entry is the step index (unique and increasing, also when the
loading goes back and forth); each file carries the step, its load factor and its path
parameter as field data (``step``, ``load_factor``, ``path``).

Under MPI every rank writes its particles as one piece (``step_NNNNN_rR.vtp``) and its owned
grid cells as another (``grid/step_NNNNN_rR.vtu``); the PVD series list the pieces as the
parts of a step (which both ParaView and ``pyvista.PVDReader`` read as one block per rank),
and rank 0 also writes the parallel indices ``step_NNNNN.pvtp`` / ``.pvtu`` that open a single
step as one data set. ``reactions.csv`` and ``summary.json`` are written by rank 0 alone, with
global counts."""

from __future__ import annotations

import base64
import dataclasses
import logging
import platform
import re
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import dolfinx
from gimpx.errors import GimpxError
from gimpx.files import dumps_lines  # also importable as gimpx.io.dumps_lines
from gimpx.points import MaterialPoints

AXES = "xyz"
VTK_CELL_TYPES = {1: 3, 2: 9, 3: 12}  # VTK_LINE, VTK_QUAD, VTK_HEXAHEDRON by dimension
STEP_FILE = re.compile(r"step_(\d{5,})")
LOG = logging.getLogger("gimpx")


def hencky_strain(F: npt.NDArray) -> npt.NDArray:
    """Total logarithmic strain ln V = 1/2 ln(F F^T) (N, 3, 3)."""
    from gimpx.kinematics.hencky import sym_log

    return 0.5 * sym_log(np.einsum("pij,pkj->pik", F, F))


def point_arrays(points: MaterialPoints) -> dict[str, npt.NDArray]:
    """The particle arrays written at each step: vectors in 3 components, tensors as 3x3.

    ``strain`` is the small strain (small-strain scenes) or the logarithmic elastic strain
    (finite strain); ``hencky_strain`` is always the total logarithmic strain of F.
    """

    def vec3(a: npt.NDArray) -> npt.NDArray:
        out = np.zeros((a.shape[0], 3))
        out[:, : a.shape[1]] = a
        return out

    arrays: dict[str, npt.NDArray] = {
        "id": points.ids,
        "X0": vec3(points.x0),
        "displacement": vec3(points.displacement),
        "stress": points.stress.reshape(-1, 9),
        "strain": points.strain.reshape(-1, 9),
        "F": points.F.reshape(-1, 9),
        "hencky_strain": hencky_strain(points.F).reshape(-1, 9),
        "volume": points.volume,
        "volume0": points.volume0,
        "half_width": vec3(points.half_width),
        "material": points.material,
    }
    for name, value in points.state.items():
        if value.ndim == 3 and value.shape[1:] == (3, 3):
            arrays[name] = value.reshape(-1, 9)
        elif value.ndim in (1, 2):
            arrays[name] = value
    return arrays


def _data_array(name: str, values: npt.NDArray) -> str:
    values = np.ascontiguousarray(values)
    if values.dtype == np.uint8:
        vtype = "UInt8"
    elif values.dtype.kind in "iu":
        values = values.astype(np.int64)
        vtype = "Int64"
    else:
        values = values.astype(np.float64)
        vtype = "Float64"
    ncomp = 1 if values.ndim == 1 else values.shape[1]
    raw = values.tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return (
        f'<DataArray type="{vtype}" Name={quoteattr(name)} NumberOfComponents="{ncomp}" '
        f'format="binary">{payload}</DataArray>'
    )


def _field_data(values: dict[str, float] | None) -> list[str]:
    """The ``<FieldData>`` block of one-value arrays (a step's index, load factor, ...)."""
    if not values:
        return []
    lines = ["<FieldData>"]
    for name, value in values.items():
        integer = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
        vtype = "Int64" if integer else "Float64"
        text = str(int(value)) if integer else repr(float(value))
        lines.append(f'<DataArray type="{vtype}" Name={quoteattr(name)} NumberOfTuples="1" '
                     f'format="ascii">{text}</DataArray>')
    return [*lines, "</FieldData>"]


def _replace_text(path: str | Path, text: str) -> None:
    """Write ``text`` to a temporary name and rename it: a reader never meets a half-written
    file."""
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _pad3(x: npt.NDArray) -> npt.NDArray[np.float64]:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    out = np.zeros((x.shape[0], 3))
    out[:, : x.shape[1]] = x
    return out


def write_vtp(path: str | Path, x: npt.NDArray, arrays: dict[str, npt.NDArray],
              field_data: dict[str, float] | None = None) -> None:
    """Write points (N, d) with point arrays as a VTK PolyData file (one vertex per point).

    Args:
        path: the ``.vtp`` file.
        x: positions (N, d), d <= 3.
        arrays: point arrays, each (N,) or (N, k).
        field_data: one value per name for the whole file (e.g. ``{"step": 3,
            "load_factor": 0.5}``); integers are written as Int64, the rest as Float64.
    """
    n = x.shape[0]
    parts = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<PolyData>",
        *_field_data(field_data),
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}">',
        "<PointData>",
        *(_data_array(k, v) for k, v in arrays.items()),
        "</PointData>",
        "<Points>",
        _data_array("Points", _pad3(x)),
        "</Points>",
        "<Verts>",
        _data_array("connectivity", np.arange(n, dtype=np.int64)),
        _data_array("offsets", np.arange(1, n + 1, dtype=np.int64)),
        "</Verts>",
        "</Piece>",
        "</PolyData>",
        "</VTKFile>",
    ]
    _replace_text(path, "\n".join(parts))


def write_vtu(path: str | Path, x: npt.NDArray, cells: npt.NDArray, cell_type: int,
              arrays: dict[str, npt.NDArray],
              field_data: dict[str, float] | None = None) -> None:
    """Write cells of one type with point arrays as a VTK UnstructuredGrid file.

    Args:
        path: the ``.vtu`` file.
        x: node positions (N, d), d <= 3.
        cells: node indices of each cell (M, k) in VTK's order for ``cell_type``.
        cell_type: the VTK cell type (3 line, 9 quad, 12 hexahedron).
        arrays: point arrays, each (N,) or (N, k).
        field_data: one value per name for the whole file (see :func:`write_vtp`).
    """
    n, m = x.shape[0], cells.shape[0]
    k = cells.shape[1] if cells.ndim == 2 else 0
    parts = [
        '<?xml version="1.0"?>',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        "<UnstructuredGrid>",
        *_field_data(field_data),
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{m}">',
        "<PointData>",
        *(_data_array(name, v) for name, v in arrays.items()),
        "</PointData>",
        "<Points>",
        _data_array("Points", _pad3(x)),
        "</Points>",
        "<Cells>",
        _data_array("connectivity", np.asarray(cells, dtype=np.int64).ravel()),
        _data_array("offsets", np.arange(1, m + 1, dtype=np.int64) * k),
        _data_array("types", np.full(m, cell_type, dtype=np.uint8)),
        "</Cells>",
        "</Piece>",
        "</UnstructuredGrid>",
        "</VTKFile>",
    ]
    _replace_text(path, "\n".join(parts))


def _write_parallel_index(path: str | Path, kind: str, pieces: list[str],
                          arrays: dict[str, npt.NDArray]) -> None:
    """The parallel index (``PPolyData``, ``PUnstructuredGrid``) of pieces (file names
    relative to ``path``) with the layout of ``arrays`` (the point arrays every piece holds)."""

    def header(name: str | None, values: npt.NDArray) -> str:
        vtype = "Int64" if values.dtype.kind in "iu" else "Float64"
        ncomp = 1 if values.ndim == 1 else values.shape[1]
        label = "" if name is None else f" Name={quoteattr(name)}"
        return f'<PDataArray type="{vtype}"{label} NumberOfComponents="{ncomp}"/>'

    lines = [
        '<?xml version="1.0"?>',
        f'<VTKFile type="P{kind}" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        f'<P{kind} GhostLevel="0">',
        "<PPointData>",
        *(header(k, v) for k, v in arrays.items()),
        "</PPointData>",
        "<PPoints>",
        header(None, np.zeros((0, 3))),
        "</PPoints>",
        *(f"<Piece Source={quoteattr(p)}/>" for p in pieces),
        f"</P{kind}>",
        "</VTKFile>",
    ]
    _replace_text(path, "\n".join(lines))


def write_pvtp(path: str | Path, pieces: list[str], arrays: dict[str, npt.NDArray]) -> None:
    """The parallel index of VTP pieces (file names relative to ``path``) with the layout of
    ``arrays`` (the point arrays every piece holds)."""
    _write_parallel_index(path, "PolyData", pieces, arrays)


def write_pvtu(path: str | Path, pieces: list[str], arrays: dict[str, npt.NDArray]) -> None:
    """The parallel index of VTU pieces (file names relative to ``path``), as
    :func:`write_pvtp`."""
    _write_parallel_index(path, "UnstructuredGrid", pieces, arrays)


def parallel_pieces(path: str | Path) -> list[Path]:
    """The piece files that a ``.pvtp`` / ``.pvtu`` index lists (paths next to the index)."""
    path = Path(path)
    return [path.parent / s for s in re.findall(r'<Piece Source="([^"]+)"/>', path.read_text())]


def read_particles(path: str | Path) -> dict[str, npt.NDArray]:
    """The arrays of a particle file: a ``.vtp`` or a ``.pvtp`` (its pieces concatenated)."""
    path = Path(path)
    if path.suffix != ".pvtp":
        return read_vtp_arrays(path)
    pieces = [read_vtp_arrays(piece) for piece in parallel_pieces(path)]
    return {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection of (time, file) entries; the files of one time are its parts
    (numbered 0, 1, ... in the order listed), e.g. the pieces of the MPI ranks."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0">',
             "<Collection>"]
    parts: dict[float, int] = {}
    for t, f in entries:
        part = parts[t] = parts.get(t, -1) + 1
        lines.append(f'<DataSet timestep="{t!r}" part="{part}" file={quoteattr(f)}/>')
    lines += ["</Collection>", "</VTKFile>"]
    _replace_text(path, "\n".join(lines))


def read_pvd(path: str | Path) -> list[tuple[float, str]]:
    """The (time, file) entries of a PVD collection, in the order listed (files relative to
    the collection's folder)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    return [(float(d.get("timestep", 0.0)), str(d.get("file"))) for d in root.iter("DataSet")]


def read_field_data(path: str | Path) -> dict[str, float | int]:
    """The field data (one value per name) of a file written by :func:`write_vtp` or
    :func:`write_vtu`; empty if it has none."""
    text = Path(path).read_text()
    block = re.search(r"<FieldData>(.*?)</FieldData>", text, re.S)
    out: dict[str, float | int] = {}
    if block is not None:
        for m in re.finditer(r'<DataArray type="(\w+)" Name="([^"]+)" NumberOfTuples="1" '
                             r'format="ascii">([^<]*)</DataArray>', block.group(1)):
            out[m.group(2)] = int(m.group(3)) if m.group(1) == "Int64" else float(m.group(3))
    return out


def step_of(name: str | Path) -> int:
    """The step index in an output file name (``.../step_00012_r1.vtp`` -> 12)."""
    m = STEP_FILE.search(Path(name).name)
    if m is None:
        raise ValueError(f"{name} is not a step file (step_NNNNN...)")
    return int(m.group(1))


_VTK_DTYPES = {"Int64": np.int64, "Float64": np.float64, "UInt8": np.uint8}


def read_vtp_arrays(path: str | Path) -> dict[str, npt.NDArray]:
    """Read back the arrays of a file written by :func:`write_vtp` (points under 'Points')
    or :func:`write_vtu`; the field data is left out (:func:`read_field_data`)."""
    text = re.sub(r"<FieldData>.*?</FieldData>", "", Path(path).read_text(), flags=re.S)
    out = {}
    for m in re.finditer(
        r'<DataArray type="(\w+)" Name="([^"]+)" NumberOfComponents="(\d+)" '
        r'format="binary">([^<]*)</DataArray>', text
    ):
        vtype, name, ncomp, payload = m.group(1), m.group(2), int(m.group(3)), m.group(4)
        raw = base64.b64decode(payload)[8:]
        arr = np.frombuffer(raw, dtype=_VTK_DTYPES.get(vtype, np.float64))
        out[name] = arr if ncomp == 1 else arr.reshape(-1, ncomp)
    return out


class OutputWriter:
    """Writes each step (every ``scene.output.every``, and the last) and the summary at the end.

    A written step is the particle file(s) and ``particles.pvd``; with ``output.grid_fields``
    the grid file(s) and ``grid.pvd``; ``summary.json``; and a checkpoint
    (:mod:`gimpx.checkpoint`) to ``DIR/checkpoint``, written last, so that a run killed at any
    point can be continued (``gimpx run --resume``) from the last written step;
    ``checkpoint=False`` turns that off, ``durable=False`` skips the fsyncs that make it
    survive a machine crash too. ``reactions.csv`` is rewritten after every step, written or
    not, and the grid's ``total_displacement`` sums every step's increment. Every file is
    written to a temporary name and renamed, so a reader (or a kill) never meets a
    half-written one.
    """

    def __init__(self, scene, checkpoint: bool = True, durable: bool = True) -> None:
        self.scene = scene
        self.directory = Path(scene.output.directory)
        self.comm = scene.grid.comm
        self.rank0 = self.comm.rank == 0
        if self.rank0:
            self.directory.mkdir(parents=True, exist_ok=True)
            (self.directory / "particles").mkdir(exist_ok=True)
            if scene.output.grid_fields:
                (self.directory / "grid").mkdir(exist_ok=True)
        self.comm.barrier()
        self.entries: list[tuple[float, str]] = []
        self.grid_entries: list[tuple[float, str]] = []
        self.t_start = time.perf_counter()
        self.checkpoint = checkpoint
        self.durable = durable
        self.resumed_from: list[int] = []
        self._total: npt.NDArray[np.float64] | None = None  # (local nodes, dim)
        self._grid_layout: tuple | None = None
        self._work = None  # a grid function for the increment with its ghosts updated

    def elapsed(self) -> float:
        """Wall time of the run so far (including the time before a restart)."""
        return time.perf_counter() - self.t_start

    # -- restart -------------------------------------------------------------------------------
    def restore(self, checkpoint) -> None:
        """Continue the output of a run from its checkpoint (:func:`gimpx.checkpoint.resume`).

        The particle and grid series go on from the checkpoint's step: files of later steps
        (written after the checkpoint, before an interruption) are removed, so are their PVD
        entries; ``reactions.csv`` is rewritten from the checkpoint's history, and the grid's
        ``total_displacement`` continues from the value in the grid file of the checkpoint's
        step. Entries of outputs written before step indices were the PVD times (times that
        were load factors, MPI entries naming the ``.pvtp`` index) are converted.
        """
        step = int(checkpoint.step_index)
        self.entries = _step_entries(self.directory, checkpoint.pvd_entries, step)
        self.t_start = time.perf_counter() - float(checkpoint.wall_time_total)
        self.resumed_from = [*checkpoint.resumed_from, step]
        grid_pvd = self.directory / "grid.pvd"
        grid_entries: list[tuple[float, str]] = []
        if self.rank0 and grid_pvd.is_file():
            try:
                grid_entries = _step_entries(self.directory, read_pvd(grid_pvd), step)
            except (OSError, SyntaxError, ValueError):  # unreadable: start it again from here
                grid_entries = []
            grid_entries = [(t, f) for t, f in grid_entries if (self.directory / f).is_file()]
        self.grid_entries = self.comm.bcast(grid_entries, root=0)
        if self.rank0:
            _remove_unlisted(self.directory / "particles", self.entries)
            write_pvd(self.directory / "particles.pvd", self.entries)
            if (self.directory / "grid").is_dir():
                _remove_unlisted(self.directory / "grid", self.grid_entries)
            if self.grid_entries or grid_pvd.is_file():
                write_pvd(grid_pvd, self.grid_entries)
            write_reactions_csv(self.directory / "reactions.csv", checkpoint.history,
                                self.scene.grid.dim)
        self.comm.barrier()
        self._total = None
        if self.scene.output.grid_fields and step > 0:
            self._total = self._read_total(step)

    def _read_total(self, step: int) -> npt.NDArray[np.float64]:
        """The total displacement at this rank's grid nodes as written with ``step`` (zero,
        with a warning, when no grid file of that step is there)."""
        grid = self.scene.grid
        files = [self.directory / f for t, f in self.grid_entries if int(t) == step]
        lattice = _node_lattice(grid)
        total = np.zeros((lattice.size, grid.dim))
        if not files:
            LOG.warning("%s: no grid file of step %d; the grid's total_displacement of the "
                        "resumed run counts from there on.", self.directory, step)
            return total
        by_lattice = np.full((int(np.prod(grid.nodes_per_axis)), grid.dim), np.nan)
        for path in files:
            arrays = read_vtp_arrays(path)
            by_lattice[arrays["lattice"]] = arrays["total_displacement"][:, : grid.dim]
        total[:] = by_lattice[lattice]
        if not np.all(np.isfinite(total)):
            raise GimpxError(f"{self.directory}: the grid files of step {step} do not cover "
                             "the grid; remove grid.pvd and grid/ to resume without them.")
        return total

    # -- one step ------------------------------------------------------------------------------
    def write_step(self, solver, record) -> None:
        """After every load step: ``reactions.csv``, the grid's total displacement, and on
        the steps to write (every ``output.every`` and the last) the particle and grid files,
        their PVD series, ``summary.json`` and the checkpoint (collective)."""
        step = record.step
        grid_fields = self.scene.output.grid_fields
        if grid_fields:
            increment = self._increment(solver)
            if self._total is None:
                self._total = np.zeros_like(increment)
            self._total += increment
        if self.rank0:
            write_reactions_csv(self.directory / "reactions.csv", solver.history,
                                solver.grid.dim)
        last = step == len(self.scene.loading.factors())
        if step % self.scene.output.every and not last:
            return
        field_data = {"step": int(step), "load_factor": float(record.load_factor),
                      "path": float(record.path)}
        arrays = point_arrays(solver.points)
        particles = self.directory / "particles"
        if self.comm.size == 1:
            name = f"step_{step:05d}.vtp"
            write_vtp(particles / name, solver.points.x, arrays, field_data)
            names = [name]
        else:
            piece = f"step_{step:05d}_r{self.comm.rank}.vtp"
            write_vtp(particles / piece, solver.points.x, arrays, field_data)
            names = self.comm.allgather(piece)
            if self.rank0:
                write_pvtp(particles / f"step_{step:05d}.pvtp", names, arrays)
        self.entries += [(float(step), f"particles/{n}") for n in names]
        if self.rank0:
            write_pvd(self.directory / "particles.pvd", self.entries)
        if grid_fields:
            self._write_grid(solver, step, increment, field_data)
        self.write_summary(solver)
        if self.checkpoint and step > 0:  # step 0 is made again by a run from the start
            from gimpx.checkpoint import write_checkpoint

            write_checkpoint(self.directory, solver, self.entries, self.elapsed(),
                             self.resumed_from, durable=self.durable)

    def _increment(self, solver) -> npt.NDArray[np.float64]:
        """The step's grid displacement increment at this rank's nodes (owned and ghost,
        ghosts updated from their owners), (local nodes, dim): ``solver.step_increment``,
        the sum over a cut step's sub-increments."""
        source = solver.step_increment
        if self._work is None or self._work.function_space != solver.grid.space:
            self._work = dolfinx.fem.Function(solver.grid.space)
        work = self._work
        work.x.array[:] = source.x.array
        work.x.scatter_forward()
        return work.x.array.reshape(-1, solver.grid.dim).copy()

    def _write_grid(self, solver, step: int, increment: npt.NDArray,
                    field_data: dict[str, float]) -> None:
        """This rank's owned grid cells with the nodal fields, the parallel index and
        ``grid.pvd`` (rank 0)."""
        grid = solver.grid
        if self._grid_layout is None:
            self._grid_layout = _grid_layout(grid)
        used, cells, cell_type, lattice, x = self._grid_layout
        assert self._total is not None
        arrays = {
            "lattice": lattice,
            "displacement_increment": _pad3(increment[used]),
            "total_displacement": _pad3(self._total[used]),
        }
        folder = self.directory / "grid"
        if self.comm.size == 1:
            name = f"step_{step:05d}.vtu"
            write_vtu(folder / name, x, cells, cell_type, arrays, field_data)
            names = [name]
        else:
            piece = f"step_{step:05d}_r{self.comm.rank}.vtu"
            write_vtu(folder / piece, x, cells, cell_type, arrays, field_data)
            names = self.comm.allgather(piece)
            if self.rank0:
                write_pvtu(folder / f"step_{step:05d}.pvtu", names, arrays)
        self.grid_entries += [(float(step), f"grid/{n}") for n in names]
        if self.rank0:
            write_pvd(self.directory / "grid.pvd", self.grid_entries)

    def write_summary(self, solver, status: str = "running", error: str | None = None) -> None:
        """Write summary.json (collective: rank 0 writes it, with global counts)."""
        scene = self.scene
        n_points = int(self.comm.allreduce(solver.points.count))
        linear = solver.linear_solver
        if not self.rank0:
            return
        summary = {
            "scene": scene.name,
            "status": status,
            "dim": scene.grid.dim,
            "scheme": scene.scheme,
            "material": type(scene.material).__name__,
            "effects": [type(e).__name__ for e in scene.effects],
            "points": n_points,
            "ranks": int(self.comm.size),
            "grid_cells": scene.grid.cells.tolist(),
            "dofs": int(scene.grid.space.dofmap.index_map.size_global * scene.grid.dim),
            "linear_solver": linear,
            "steps": [
                {
                    "step": r.step,
                    "load_factor": r.load_factor,
                    "iterations": r.iterations,
                    "residuals": r.residuals,
                    "cuts": r.cuts,
                    "wall_time": r.wall_time,
                    "active_nodes": r.active_nodes,
                    "reactions": r.reactions,
                    "linear_iterations": list(r.linear_iterations),
                    **({"terms": r.terms} if r.terms else {}),
                    "substeps": list(r.substeps),
                }
                for r in solver.history
            ],
            "initial_step": (None if getattr(solver, "initial_step", None) is None
                             else dataclasses.asdict(solver.initial_step)),
            "wall_time_by_phase": dict(solver.timer.totals),
            "wall_time_total": self.elapsed(),
            "resumed_from_steps": list(self.resumed_from),
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "dolfinx": dolfinx.__version__},
        }
        if error is not None:
            summary["error"] = error
        tmp = self.directory / "summary.json.tmp"
        tmp.write_text(dumps_lines(summary))
        tmp.replace(self.directory / "summary.json")

    def close(self, solver, error: str | None = None) -> None:
        """Write the final summary: status "completed" when every load step ran, else
        "failed" (with the ``error`` message when given)."""
        done = solver.step_index == len(self.scene.loading.factors())
        self.write_summary(solver, "completed" if done else "failed", error)


def reaction_columns(names: list[str], dim: int) -> list[str]:
    """The CSV columns of the reactions: ``NAME_x``, ``NAME_y``, ... per reaction name."""
    return [f"{name}_{AXES[a]}" for name in names for a in range(dim)]


def write_reactions_csv(path: str | Path, history, dim: int) -> None:
    """The reactions of every step of ``history`` (:class:`gimpx.solver.StepRecord`) as CSV:
    columns ``step``, ``load_factor``, ``path`` and ``NAME_x``, ``NAME_y``, ... for each
    reaction (the force the constraint exerts on the body, summed over its nodes). A step
    without a reaction that others have leaves its cells empty."""
    names: list[str] = []
    for record in history:
        names += [n for n in record.reactions if n not in names]
    lines = [",".join(["step", "load_factor", "path", *reaction_columns(names, dim)])]
    for record in history:
        row = [str(int(record.step)), repr(float(record.load_factor)), repr(float(record.path))]
        for name in names:
            force = record.reactions.get(name)
            row += ([repr(float(f)) for f in force] if force is not None else [""] * dim)
        lines.append(",".join(row))
    _replace_text(path, "\n".join(lines) + "\n")


def _node_lattice(grid) -> npt.NDArray[np.int64]:
    """The flat lattice index of each of this rank's grid nodes (local node order)."""
    node_x = grid.space.tabulate_dof_coordinates()[:, : grid.dim]
    ijk = np.rint((node_x - grid.lower) / grid.spacing).astype(np.int64)
    return grid.lattice_flat(ijk)


def _grid_layout(grid) -> tuple:
    """What this rank writes of the grid: the local nodes its owned cells use, the cells
    (in VTK's node order, indices into those nodes), the VTK cell type, the nodes' flat
    lattice indices and their exact lattice coordinates."""
    from dolfinx.plot import vtk_mesh

    topology, _, _ = vtk_mesh(grid.space)
    per_cell = 2**grid.dim
    cells = topology.reshape(-1, per_cell + 1)[:, 1:].astype(np.int64)
    used, local_cells = np.unique(cells, return_inverse=True)
    cells = local_cells.reshape(cells.shape)
    lattice = _node_lattice(grid)[used]
    return used, cells, VTK_CELL_TYPES[grid.dim], lattice, grid.lattice_coordinates(lattice)


def _step_entries(directory: Path, entries, step: int) -> list[tuple[float, str]]:
    """PVD entries of the steps up to ``step``, timed by their step index; an entry naming a
    parallel index (``.pvtp`` / ``.pvtu``) is replaced by the pieces it lists."""
    out: list[tuple[float, str]] = []
    for _, name in entries:
        k = step_of(name)
        if k > step:
            continue
        path = directory / name
        if path.suffix in (".pvtp", ".pvtu") and path.is_file():
            folder = Path(name).parent
            out += [(float(k), (folder / p.name).as_posix()) for p in parallel_pieces(path)]
        else:
            out.append((float(k), name))
    return out


def _remove_unlisted(folder: Path, entries: list[tuple[float, str]]) -> None:
    """Remove the step files of ``folder`` whose step is not listed (and temporary files)."""
    listed = {int(t) for t, _ in entries}
    for path in folder.glob("step_*"):
        if path.suffix == ".tmp" or not STEP_FILE.match(path.name):
            path.unlink(missing_ok=True)
        elif step_of(path) not in listed:
            path.unlink(missing_ok=True)
