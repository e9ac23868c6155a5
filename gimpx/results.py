"""Reading a run's output directory back: :func:`read_results`.

``read_results(DIR)`` gives the written steps in order, each with its step index, load factor,
path parameter and PVD time, the particles (every point array of :func:`gimpx.io.point_arrays`
and ``Points``, the pieces of all MPI ranks joined) and the grid fields, read on first use; and
the run's ``summary.json`` with the reactions of every step. It needs neither PyVista nor VTK;
:meth:`ResultStep.polydata` hands the particles to PyVista when it is installed.
See ``docs/outputs.md`` for the files themselves.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.io import (
    AXES,
    parallel_pieces,
    read_field_data,
    read_pvd,
    read_vtp_arrays,
    step_of,
)


def _join(pieces: list[dict[str, npt.NDArray]]) -> dict[str, npt.NDArray]:
    """The arrays of several pieces concatenated (pieces without points count too)."""
    if not pieces:
        return {}
    return {k: np.concatenate([p[k] for p in pieces if k in p]) for k in pieces[0]}


@dataclass
class ResultStep:
    """One written step of a run.

    Attributes:
        step: the load step index (1, 2, ...).
        load_factor: the load factor at the end of the step.
        path: the path parameter at the end of the step (the load factor, or the controlled
            measure under indirect control).
        time: the step's time in the PVD series (the step index).
        files: the particle file(s) of the step (one per MPI rank of the run).
        grid_files: the grid file(s) of the step (empty without ``output.grid_fields``).
        record: the step's entry of ``summary.json`` (iterations, residuals, reactions, ...),
            empty when the summary does not list it.
    """

    step: int
    load_factor: float
    path: float
    time: float
    files: list[Path]
    grid_files: list[Path] = field(default_factory=list)
    record: dict = field(default_factory=dict)

    @property
    def reactions(self) -> dict[str, npt.NDArray[np.float64]]:
        """Reaction force of each constraint at this step, name -> (dim,)."""
        return {k: np.asarray(v, dtype=float) for k, v in self.record.get("reactions", {}).items()}

    @cached_property
    def points(self) -> dict[str, npt.NDArray]:
        """The particle arrays of the step: ``Points`` (N, 3) and every point array, (N,) or
        (N, k), the pieces of all ranks joined (order: rank 0's points first)."""
        arrays = _join([read_vtp_arrays(f) for f in self.files])
        return {k: v for k, v in arrays.items() if k not in ("connectivity", "offsets")}

    @cached_property
    def grid(self) -> dict[str, npt.NDArray]:
        """The grid fields of the step, one row per lattice node in lattice order (axis 0
        fastest): ``Points`` (n, 3), ``lattice`` (n,), ``displacement_increment`` and
        ``total_displacement`` (n, 3). Raises GimpxError when the run wrote no grid fields."""
        if not self.grid_files:
            raise GimpxError(f"step {self.step} has no grid fields (the run was made with "
                             "output.grid_fields = false).")
        arrays = _join([read_vtp_arrays(f) for f in self.grid_files])
        _, first = np.unique(arrays["lattice"], return_index=True)
        return {k: v[first] for k, v in arrays.items()
                if k not in ("connectivity", "offsets", "types")}

    def polydata(self):
        """The particles as a ``pyvista.PolyData`` with every point array (needs PyVista)."""
        try:
            import pyvista
        except ImportError as exc:
            raise GimpxError("ResultStep.polydata needs PyVista: pip install 'gimpx[viz]' "
                             "(ResultStep.points has the same arrays without it).") from exc
        arrays = dict(self.points)
        poly = pyvista.PolyData(np.asarray(arrays.pop("Points"), dtype=float).reshape(-1, 3))
        for name, value in arrays.items():
            poly.point_data[name] = value
        for name, value in (("step", self.step), ("load_factor", self.load_factor),
                            ("path", self.path)):
            poly.field_data[name] = np.array([value])
        return poly


class Results(Sequence[ResultStep]):
    """The written steps of a run (a sequence of :class:`ResultStep`, in step order) and its
    summary.

    Attributes:
        directory: the output directory.
        summary: ``summary.json`` as a dict (empty if it is missing).
    """

    def __init__(self, directory: Path, steps: list[ResultStep], summary: dict) -> None:
        """Made by :func:`read_results`.

        Args:
            directory: the output directory.
            steps: the written steps, in order.
            summary: the parsed ``summary.json``.
        """
        self.directory = directory
        self.steps = steps
        self.summary = summary

    @overload
    def __getitem__(self, index: int) -> ResultStep: ...

    @overload
    def __getitem__(self, index: slice) -> list[ResultStep]: ...

    def __getitem__(self, index):
        return self.steps[index]

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[ResultStep]:
        return iter(self.steps)

    def __repr__(self) -> str:
        return f"Results({str(self.directory)!r}, {len(self)} written steps)"

    def at_step(self, step: int) -> ResultStep:
        """The written step with index ``step``.

        Args:
            step: the load step index.

        Returns:
            Its :class:`ResultStep`.

        Raises:
            GimpxError: the step was not written (the message names the written ones).
        """
        for s in self.steps:
            if s.step == step:
                return s
        raise GimpxError(f"step {step} was not written; written steps: "
                         f"{', '.join(str(s.step) for s in self.steps)}.")

    @property
    def history(self) -> list[dict]:
        """Every step's record from ``summary.json`` (also the steps not written)."""
        return list(self.summary.get("steps", []))

    @property
    def reaction_names(self) -> list[str]:
        """The names of the reactions recorded in the summary."""
        names: list[str] = []
        for record in self.history:
            names += [n for n in record.get("reactions", {}) if n not in names]
        return names

    def reactions(self, name: str) -> npt.NDArray[np.float64]:
        """The reaction ``name`` at every step of the summary.

        Args:
            name: a constraint's label (``summary.json``'s reactions).

        Returns:
            (n_steps, dim) forces.

        Raises:
            GimpxError: an unknown name (the message lists the known ones).
        """
        if name not in self.reaction_names:
            known = ", ".join(self.reaction_names) or "none (no constraints)"
            raise GimpxError(f"unknown reaction '{name}'; this run has: {known}.")
        dim = int(self.summary.get("dim", 0)) or max(
            len(r["reactions"][name]) for r in self.history if name in r.get("reactions", {}))
        return np.array([r.get("reactions", {}).get(name, [np.nan] * dim)
                         for r in self.history], dtype=float).reshape(-1, dim)


def _entries_by_step(directory: Path, pvd: Path) -> dict[int, tuple[float, list[Path]]]:
    grouped: dict[int, tuple[float, list[Path]]] = {}
    for t, name in read_pvd(pvd):
        k = step_of(name)
        files = [directory / name]
        if files[0].suffix in (".pvtp", ".pvtu"):  # a series written before pieces were listed
            files = parallel_pieces(files[0])
        grouped.setdefault(k, (t, []))[1].extend(files)
    return grouped


def read_results(directory: str | Path) -> Results:
    """The output of a run (``gimpx run --out DIR`` or ``Scene.run(DIR)``), step by step.

    Args:
        directory: the output directory (holding ``particles.pvd``).

    Returns:
        A :class:`Results`: ``results[i]`` is the i-th written step (``.step``,
        ``.load_factor``, ``.path``, ``.time``, ``.points``, ``.grid``, ``.reactions``);
        ``results.summary`` the summary and ``results.reactions(name)`` a reaction at every
        step, (n_steps, dim).

    Raises:
        GimpxError: the directory or its ``particles.pvd`` is missing or unreadable.
    """
    directory = Path(directory)
    pvd = directory / "particles.pvd"
    if not pvd.is_file():
        what = "does not exist" if not directory.exists() else "has no particles.pvd"
        raise GimpxError(f"{directory} {what}; give the output directory of a gimpx run "
                         "(gimpx run SCENE --out DIR).")
    summary: dict[str, Any] = {}
    if (directory / "summary.json").is_file():
        try:
            summary = json.loads((directory / "summary.json").read_text())
        except json.JSONDecodeError as exc:
            raise GimpxError(f"{directory / 'summary.json'} is not valid JSON: {exc}.") from exc
    try:
        particles = _entries_by_step(directory, pvd)
        grid = _entries_by_step(directory, directory / "grid.pvd") \
            if (directory / "grid.pvd").is_file() else {}
    except (ValueError, OSError, SyntaxError) as exc:  # ParseError is a SyntaxError
        raise GimpxError(f"{directory}: cannot read the PVD series: {exc}.") from exc
    records = {int(r["step"]): r for r in summary.get("steps", [])}
    steps = []
    for k in sorted(particles):
        t, files = particles[k]
        meta = read_field_data(files[0]) if files and files[0].is_file() else {}
        record = records.get(k, {})
        load_factor = meta.get("load_factor", record.get("load_factor", t))
        steps.append(ResultStep(step=k, load_factor=float(load_factor),
                                path=float(meta.get("path", record.get("path", load_factor))),
                                time=float(t), files=files,
                                grid_files=grid.get(k, (t, []))[1], record=record))
    return Results(directory, steps, summary)


def read_reactions_csv(path: str | Path) -> dict[str, npt.NDArray[np.float64]]:
    """The columns of a ``reactions.csv`` (a file, or the output directory holding it):
    ``step``, ``load_factor``, ``path`` and ``NAME_x``, ``NAME_y``, ... each (n_steps,)
    (empty cells, a reaction missing at a step, are NaN).

    Raises:
        GimpxError: the file is missing or not a reactions table.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "reactions.csv"
    if not path.is_file():
        raise GimpxError(f"no reactions table at {path}; gimpx writes reactions.csv into the "
                         "output directory of every run.")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:2] != ["step", "load_factor"]:
        raise GimpxError(f"{path} is not a gimpx reactions table (its first columns must be "
                         "step,load_factor).")
    header, body = rows[0], rows[1:]
    return {name: np.array([float(r[i]) if r[i] != "" else np.nan for r in body])
            for i, name in enumerate(header)}


def component_index(component: str | int, dim: int) -> int:
    """0, 1, 2 for "x", "y", "z" (or the index itself), checked against ``dim``."""
    index = AXES.find(component) if isinstance(component, str) else int(component)
    if isinstance(component, str) and len(component) != 1:
        index = -1
    if not 0 <= index < dim:
        raise GimpxError(f"unknown component {component!r}; use one of "
                         f"{', '.join(AXES[:dim])} (or 0..{dim - 1}).")
    return index
