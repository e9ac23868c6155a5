"""Output: particles as VTP files with a PVD series, grid fields through DOLFINx (VTX),
and ``summary.json`` (per-step load factor, residuals, iterations, wall time; totals).

Under MPI every rank writes its particles as one piece (``step_NNNNN_rR.vtp``) and rank 0 the
index ``step_NNNNN.pvtp`` that ParaView opens as one data set; the PVD series lists the
indices. The grid fields go through DOLFINx's parallel VTX writer; ``summary.json`` is written
once, by rank 0, with global counts."""

from __future__ import annotations

import base64
import platform
import time
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import dolfinx
from gimpx.files import dumps_lines  # also importable as gimpx.io.dumps_lines
from gimpx.points import MaterialPoints


def hencky_strain(F: npt.NDArray) -> npt.NDArray:
    """Total logarithmic strain ln V = 1/2 ln(F F^T) (N, 3, 3)."""
    from gimpx.finite_strain import sym_log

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
    }
    for name, value in points.state.items():
        if value.ndim == 3 and value.shape[1:] == (3, 3):
            arrays[name] = value.reshape(-1, 9)
        elif value.ndim in (1, 2):
            arrays[name] = value
    return arrays


def _data_array(name: str, values: npt.NDArray) -> str:
    values = np.ascontiguousarray(values)
    if values.dtype.kind in "iu":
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


def write_vtp(path: str | Path, x: npt.NDArray, arrays: dict[str, npt.NDArray]) -> None:
    """Write points (N, d) with point arrays as a VTK PolyData file (one vertex per point)."""
    n = x.shape[0]
    xyz = np.zeros((n, 3))
    xyz[:, : x.shape[1]] = x
    parts = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<PolyData>",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}">',
        "<PointData>",
        *(_data_array(k, v) for k, v in arrays.items()),
        "</PointData>",
        "<Points>",
        _data_array("Points", xyz),
        "</Points>",
        "<Verts>",
        _data_array("connectivity", np.arange(n, dtype=np.int64)),
        _data_array("offsets", np.arange(1, n + 1, dtype=np.int64)),
        "</Verts>",
        "</Piece>",
        "</PolyData>",
        "</VTKFile>",
    ]
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("\n".join(parts))
    tmp.replace(path)  # a reader never sees a half-written file


def write_pvtp(path: str | Path, pieces: list[str], arrays: dict[str, npt.NDArray]) -> None:
    """The parallel index of VTP pieces (file names relative to ``path``) with the layout of
    ``arrays`` (the point arrays every piece holds)."""

    def header(name: str | None, values: npt.NDArray) -> str:
        vtype = "Int64" if values.dtype.kind in "iu" else "Float64"
        ncomp = 1 if values.ndim == 1 else values.shape[1]
        label = "" if name is None else f" Name={quoteattr(name)}"
        return f'<PDataArray type="{vtype}"{label} NumberOfComponents="{ncomp}"/>'

    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PPolyData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        '<PPolyData GhostLevel="0">',
        "<PPointData>",
        *(header(k, v) for k, v in arrays.items()),
        "</PPointData>",
        "<PPoints>",
        header(None, np.zeros((0, 3))),
        "</PPoints>",
        *(f"<Piece Source={quoteattr(p)}/>" for p in pieces),
        "</PPolyData>",
        "</VTKFile>",
    ]
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


def read_particles(path: str | Path) -> dict[str, npt.NDArray]:
    """The arrays of a particle file: a ``.vtp`` or a ``.pvtp`` (its pieces concatenated)."""
    import re

    path = Path(path)
    if path.suffix != ".pvtp":
        return read_vtp_arrays(path)
    sources = re.findall(r'<Piece Source="([^"]+)"/>', path.read_text())
    pieces = [read_vtp_arrays(path.parent / source) for source in sources]
    return {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> None:
    """A ParaView collection of (time, file) entries."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="1.0">',
             "<Collection>"]
    lines += [f'<DataSet timestep="{t!r}" part="0" file={quoteattr(f)}/>' for t, f in entries]
    lines += ["</Collection>", "</VTKFile>"]
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


def read_vtp_arrays(path: str | Path) -> dict[str, npt.NDArray]:
    """Read back the arrays of a file written by :func:`write_vtp` (points under 'Points')."""
    import re

    text = Path(path).read_text()
    out = {}
    for m in re.finditer(
        r'<DataArray type="(\w+)" Name="([^"]+)" NumberOfComponents="(\d+)" '
        r'format="binary">([^<]*)</DataArray>', text
    ):
        vtype, name, ncomp, payload = m.group(1), m.group(2), int(m.group(3)), m.group(4)
        raw = base64.b64decode(payload)[8:]
        arr = np.frombuffer(raw, dtype=np.int64 if vtype == "Int64" else np.float64)
        out[name] = arr if ncomp == 1 else arr.reshape(-1, ncomp)
    return out


class OutputWriter:
    """Writes each step (every ``scene.output.every``, and the last) and the summary at the end.

    Every written step also writes a checkpoint (:mod:`gimpx.checkpoint`) to ``DIR/checkpoint``,
    after the step's particle file, PVD and summary, so that a run killed at any point can be
    continued (``gimpx run --resume``) from the last written step; ``checkpoint=False`` turns
    that off, ``durable=False`` skips the fsyncs that make it survive a machine crash too.
    Particle files, PVD and summary are each written to a temporary name and renamed, so a
    reader (or a kill) never meets a half-written one.
    """

    def __init__(self, scene, checkpoint: bool = True, durable: bool = True) -> None:
        self.scene = scene
        self.directory = Path(scene.output.directory)
        self.comm = scene.grid.comm
        self.rank0 = self.comm.rank == 0
        if self.rank0:
            self.directory.mkdir(parents=True, exist_ok=True)
            (self.directory / "particles").mkdir(exist_ok=True)
        self.comm.barrier()
        self.entries: list[tuple[float, str]] = []
        self.t_start = time.perf_counter()
        self.checkpoint = checkpoint
        self.durable = durable
        self.resumed_from: list[int] = []
        self.vtx_name = "grid_increment.bp"
        self._vtx = None

    def elapsed(self) -> float:
        """Wall time of the run so far (including the time before a restart)."""
        return time.perf_counter() - self.t_start

    def restore(self, checkpoint) -> None:
        """Continue the output of a run from its checkpoint (:func:`gimpx.checkpoint.resume`):
        the PVD series goes on from the checkpoint's entries, particle files of later steps
        (written after the checkpoint, before an interruption) are removed, and the grid
        fields go to a new file ``grid_increment_from_step_NNNNN.bp`` (ADIOS2 files cannot be
        appended to), so the earlier series is kept."""
        step = int(checkpoint.step_index)
        self.entries = list(checkpoint.pvd_entries)
        self.t_start = time.perf_counter() - float(checkpoint.wall_time_total)
        self.resumed_from = [*checkpoint.resumed_from, step]
        listed = {Path(name).stem for _, name in self.entries}  # step_NNNNN
        if self.rank0:
            for path in (self.directory / "particles").glob("step_*.*vtp*"):
                if path.suffix == ".tmp" or path.name.split(".")[0][:10] not in listed:
                    path.unlink(missing_ok=True)
            write_pvd(self.directory / "particles.pvd", self.entries)
        self.comm.barrier()
        if step > 0:
            self.vtx_name = f"grid_increment_from_step_{step + 1:05d}.bp"

    def write_step(self, solver, record) -> None:
        step = record.step
        last = step == len(self.scene.loading.factors())
        if step % self.scene.output.every and not last:
            return
        arrays = point_arrays(solver.points)
        if self.comm.size == 1:
            name = f"particles/step_{step:05d}.vtp"
            write_vtp(self.directory / name, solver.points.x, arrays)
        else:
            name = f"particles/step_{step:05d}.pvtp"
            piece = f"step_{step:05d}_r{self.comm.rank}.vtp"
            write_vtp(self.directory / "particles" / piece, solver.points.x, arrays)
            pieces = self.comm.gather(piece, root=0)
            if self.rank0:
                write_pvtp(self.directory / name, pieces, arrays)
        self.entries.append((float(record.load_factor), name))
        if self.rank0:
            write_pvd(self.directory / "particles.pvd", self.entries)
        if self.scene.output.grid_fields:
            if self._vtx is None:
                self._vtx = dolfinx.io.VTXWriter(
                    solver.grid.comm, self.directory / self.vtx_name, [solver.increment]
                )
            self._vtx.write(float(record.load_factor))
        self.write_summary(solver)
        if self.checkpoint:
            from gimpx.checkpoint import write_checkpoint

            write_checkpoint(self.directory, solver, self.entries, self.elapsed(),
                             self.resumed_from, durable=self.durable)

    def write_summary(self, solver, status: str = "running", error: str | None = None) -> None:
        """Write summary.json (collective: rank 0 writes it, with global counts)."""
        scene = self.scene
        n_points = int(self.comm.allreduce(solver.points.count))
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
                }
                for r in solver.history
            ],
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
        """Close the grid-field file and write the final summary: status "completed" when
        every load step ran, else "failed" (with the ``error`` message when given)."""
        if self._vtx is not None:
            self._vtx.close()
            self._vtx = None
        done = solver.step_index == len(self.scene.loading.factors())
        self.write_summary(solver, "completed" if done else "failed", error)
