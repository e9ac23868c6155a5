"""Run directories and run sizes: what gimpx may write where, and what fits in memory.

A run directory holds the output of one run: ``summary.json``, ``particles.pvd``,
``particles/``, ``grid.pvd``, ``grid/``, ``reactions.csv``, ``checkpoint/``, ``particles.png``
(and ``grid_increment*.bp`` of older versions). A finished (or
interrupted) run is never replaced silently: :func:`prepare_run_directory` refuses a directory
that holds a run unless the caller asks to ``"overwrite"`` it (then gimpx's own files are
removed first, never anything else) or to ``"resume"`` it. All checks run before anything is
touched, so a run refused (or a scene found invalid between :func:`check_run_directory` and
:func:`prepare_run_directory`) leaves the directory as it was.

:func:`check_run_size` refuses a scene whose grid, points or load steps cannot fit in the
machine's memory, before anything is allocated.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gimpx.errors import GimpxError

log = logging.getLogger("gimpx")

Mode = Literal["new", "overwrite", "resume"]
MODES = ("new", "overwrite", "resume")

#: Entries whose presence marks a directory as holding a gimpx run.
RUN_MARKERS = ("summary.json", "particles.pvd", "checkpoint", "particles")


def run_files(directory: Path) -> list[Path]:
    """gimpx's own output entries in ``directory`` (files and folders), sorted by name.

    Args:
        directory: an existing folder.

    Returns:
        The entries a run writes: ``summary.json``, ``particles.pvd``, ``particles/``,
        ``grid.pvd``, ``grid/``, ``reactions.csv``, ``checkpoint/``, ``particles.png``, their
        temporaries, and the ``grid_increment*.bp`` of older versions.
    """
    names = {"summary.json", "summary.json.tmp", "particles.pvd", "particles.pvd.tmp",
             "particles", "grid.pvd", "grid.pvd.tmp", "grid", "reactions.csv",
             "reactions.csv.tmp", "checkpoint", "particles.png"}
    found = [p for p in directory.iterdir()
             if p.name in names or (p.name.startswith("grid_increment") and
                                    p.name.endswith(".bp"))]
    return sorted(found, key=lambda p: p.name)


def holds_run(directory: Path) -> list[str]:
    """The run markers (:data:`RUN_MARKERS`) present in ``directory`` (empty: no run)."""
    return [name for name in RUN_MARKERS if (directory / name).exists()]


@dataclass
class RunDirectory:
    """What :func:`check_run_directory` found and what :func:`prepare_run_directory` does.

    Attributes:
        path: the run directory.
        mode: ``"new"``, ``"overwrite"`` or ``"resume"``.
        exists: whether the directory exists already.
        remove: gimpx's output entries of an earlier run that ``"overwrite"`` removes.
    """

    path: Path
    mode: Mode
    exists: bool
    remove: list[Path] = field(default_factory=list)


def _flag(flags: dict[str, str] | None) -> dict[str, str]:
    names = {"overwrite": "--overwrite", "resume": "--resume", "out": "--out"}
    if flags:
        names.update(flags)
    return names


def _check(path: Path, mode: Mode, flags: dict[str, str]) -> RunDirectory:
    if mode not in MODES:
        raise GimpxError(f"unknown run-directory mode {mode!r}; use one of {', '.join(MODES)}.")
    out = flags["out"]
    if path.exists() and not path.is_dir():
        raise GimpxError(
            f"{out} {path} is an existing file, not a directory: give a directory for the "
            "output (a new or an empty one)."
        )
    # the nearest existing ancestor must be a writable directory
    ancestor = path
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise GimpxError(
            f"{out} {path} lies under the file {ancestor}, which is not a directory: choose an "
            "output directory elsewhere."
        )
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise GimpxError(
            f"{out} {path}: the directory {ancestor} is not writable: choose an output "
            "directory where you can write."
        )
    exists = path.is_dir()
    if mode == "resume":  # whether it holds a checkpoint is for gimpx.checkpoint to say
        return RunDirectory(path, mode, exists)
    markers = holds_run(path) if exists else []
    if markers and mode == "new":
        resume = f" {flags['resume']} to continue it," if flags["resume"] else ""
        raise GimpxError(
            f"{path} already holds a gimpx run ({', '.join(markers)}): add "
            f"{flags['overwrite']} to replace it,{resume} or choose another {out} directory."
        )
    remove = run_files(path) if exists and mode == "overwrite" else []
    return RunDirectory(path, mode, exists, remove)


def _collective(comm, work):
    """Run ``work()`` on rank 0 and give every rank its result or its error (no rank is left
    waiting when rank 0 fails)."""
    if comm is None or comm.size == 1:
        return work()
    result, error, failure = None, None, None
    if comm.rank == 0:
        try:
            result = work()
        except Exception as exc:  # noqa: BLE001 - re-raised below, on every rank
            failure, error = exc, str(exc)
    result, error = comm.bcast((result, error), root=0)
    if failure is not None:
        raise failure
    if error is not None:
        raise GimpxError(error)
    return result


def check_run_directory(path: str | Path, mode: Mode = "new", comm=None,
                        flags: dict[str, str] | None = None) -> RunDirectory:
    """Check that a run may write to ``path`` in ``mode``; touches nothing.

    Args:
        path: the run directory (need not exist).
        mode: ``"new"`` (refuse a directory that holds a run), ``"overwrite"`` (replace the run
            it holds) or ``"resume"`` (continue the run it holds).
        comm: an MPI communicator: rank 0 checks, every rank gets the same result or error.
        flags: how the options are named in messages, e.g. ``{"overwrite": "overwrite=True"}``
            for the Python API (defaults: ``--overwrite``, ``--resume``, ``--out``; an empty
            ``"resume"`` leaves resuming out of the message).

    Returns:
        The plan that :func:`prepare_run_directory` carries out.

    Raises:
        GimpxError: ``path`` is a file or lies under one, its folder is not writable, or it
            holds a run and ``mode`` is ``"new"``.
    """
    names = _flag(flags)
    return _collective(comm, lambda: _check(Path(path), mode, names))


def prepare_run_directory(path: str | Path, mode: Mode = "new", comm=None,
                          flags: dict[str, str] | None = None) -> RunDirectory:
    """Check ``path`` (:func:`check_run_directory`), then make it ready for a run.

    ``"new"`` and ``"overwrite"`` create the directory; ``"overwrite"`` first removes the
    earlier run's output (only gimpx's own files and folders, see :func:`run_files`; any other
    file stays) and logs what it removed. ``"resume"`` changes nothing (whether the directory
    holds a checkpoint is checked by :func:`gimpx.checkpoint.read_checkpoint`). Finally the
    directory is checked to accept a file (a read-only file system is found here).

    Args:
        path: the run directory.
        mode: ``"new"``, ``"overwrite"`` or ``"resume"``.
        comm: an MPI communicator: rank 0 works on the file system, every rank gets the result.
        flags: option names for messages (see :func:`check_run_directory`).

    Returns:
        What was found and done.

    Raises:
        GimpxError: as :func:`check_run_directory`, or when the directory cannot be created or
            written to.
    """
    names = _flag(flags)

    def work() -> RunDirectory:
        plan = _check(Path(path), mode, names)
        removed = [p.name + ("/" if p.is_dir() else "") for p in plan.remove]
        try:
            for entry in plan.remove:
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
            if plan.mode != "resume":
                plan.path.mkdir(parents=True, exist_ok=True)
            if plan.path.is_dir():
                with tempfile.TemporaryFile(dir=plan.path):
                    pass
        except OSError as exc:
            raise GimpxError(
                f"cannot write to the output directory {plan.path} ({exc.strerror or exc}): "
                "choose a directory where you can write."
            ) from exc
        if removed:
            log.info("removed the earlier run in %s (%s)", plan.path, ", ".join(removed))
        return plan

    return _collective(comm, work)


# -- run size -------------------------------------------------------------------------------------
#: Lower bounds of the memory a run needs, in bytes: per grid cell (mesh, function space,
#: matrix rows of its nodes), per material point (arrays, state, stencil) and per load step
#: (load factor, step record, summary line), from the peak memory of benchmarks/scaling.py
#: (2D: 2.7 GiB for 1e6 points on 2.5e5 cells; 3D: 1.9 GiB for 2e5 points on 2.4e4 cells)
#: rounded down, so that a scene is refused only when it surely does not fit.
BYTES_PER_CELL = {1: 200, 2: 500, 3: 2000}
BYTES_PER_POINT = {1: 500, 2: 1000, 3: 3000}
BYTES_PER_STEP = 300


def machine_memory() -> tuple[int, int | None]:
    """The machine's physical memory and the memory available now, in bytes.

    Returns:
        ``(total, available)`` from ``/proc/meminfo`` (MemTotal, MemAvailable), else from
        ``os.sysconf`` (available None when unknown).
    """
    try:
        info = {}
        with open("/proc/meminfo") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                info[key] = int(rest.split()[0]) * 1024
        return info["MemTotal"], info.get("MemAvailable")
    except (OSError, KeyError, ValueError, IndexError):
        page = os.sysconf("SC_PAGE_SIZE")
        total = page * os.sysconf("SC_PHYS_PAGES")
        try:
            available = page * os.sysconf("SC_AVPHYS_PAGES")
        except (ValueError, OSError):
            available = None
        return total, available


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def run_size_estimate(cells: Sequence[float], steps: float, points_estimate: float) -> float:
    """A lower bound of the memory (bytes) of a run: grid cells, points and load steps.

    Args:
        cells: cells per axis of the background grid (1 to 3 entries).
        steps: number of load steps.
        points_estimate: number of material points.

    Returns:
        The estimate in bytes (a float: it may exceed any integer type).
    """
    dim = min(max(len(cells), 1), 3)
    n_cells = float(np.prod([float(c) for c in cells]))
    return (n_cells * BYTES_PER_CELL[dim] + float(points_estimate) * BYTES_PER_POINT[dim]
            + float(steps) * BYTES_PER_STEP)


def check_run_size(cells: Sequence[float], steps: float, points_estimate: float,
                   memory: int | None = None) -> float:
    """Refuse a run that cannot fit in memory, before anything is allocated.

    Args:
        cells: cells per axis of the background grid.
        steps: number of load steps.
        points_estimate: number of material points.
        memory: bytes of memory to compare with (default: the machine's physical memory,
            :func:`machine_memory`).

    Returns:
        The estimate in bytes (:func:`run_size_estimate`) when it fits.

    Raises:
        GimpxError: the estimate exceeds ``memory``; the message gives both and what dominates.
    """
    need = run_size_estimate(cells, steps, points_estimate)
    available = None
    if memory is None:
        memory, available = machine_memory()
    if need <= memory:
        return need
    dim = min(max(len(cells), 1), 3)
    n_cells = float(np.prod([float(c) for c in cells]))
    parts = {
        f"{n_cells:.3g} grid cells": n_cells * BYTES_PER_CELL[dim],
        f"{float(points_estimate):.3g} material points": float(points_estimate)
        * BYTES_PER_POINT[dim],
        f"{float(steps):.3g} load steps": float(steps) * BYTES_PER_STEP,
    }
    what = max(parts, key=parts.get)
    have = f"{_gib(memory)} of memory" + ("" if available is None else
                                            f" ({_gib(available)} available)")
    raise GimpxError(
        f"the run needs at least {_gib(need)} of memory, mostly for {what}, but the machine "
        f"has {have}: use fewer cells, points or load steps."
    )


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(value)
    return float(value)


def scene_size(table: dict[str, Any], steps: int | None = None) -> tuple[list[float], float,
                                                                          float] | None:
    """Cells, load steps and an estimate of the points of a scene table (parsed TOML).

    Args:
        table: the scene as read from TOML (not yet built).
        steps: a number of load steps that replaces the scene's (``gimpx run --steps``).

    Returns:
        ``(cells, steps, points)``, or None when the table is too malformed to tell (building
        the scene then reports the problem).
    """
    try:
        grid = table["grid"]
        cells = [_number(c) for c in grid["cells"]]
        lower = np.array([_number(v) for v in grid["lower"]])
        upper = np.array([_number(v) for v in grid["upper"]])
        if not 1 <= len(cells) <= 3 or lower.size != len(cells) or upper.size != len(cells):
            return None
        extent = upper - lower
        if np.any(extent <= 0) or min(cells) < 1:
            return None
        bodies = table.get("body", [])
        bodies = bodies if isinstance(bodies, list) else [bodies]
        points = 0.0
        for body in bodies:
            ppc = body["points_per_cell"]
            ppc = [_number(p) for p in (ppc if isinstance(ppc, list) else [ppc] * len(cells))]
            fraction = 1.0
            box = body.get("box")
            if box is not None:
                lo = np.maximum(np.array([_number(v) for v in box["lower"]]), lower)
                hi = np.minimum(np.array([_number(v) for v in box["upper"]]), upper)
                fraction = float(np.prod(np.clip((hi - lo) / extent, 0.0, 1.0)))
            points += float(np.prod(cells)) * fraction * float(np.prod(ppc))
        if steps is None:
            loading = table.get("loading", {})
            factors = loading.get("factors")
            steps = len(factors) if isinstance(factors, list) else _number(
                loading.get("steps", 1))
        return cells, float(steps), points
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
