"""Shared helpers for the demos: output folders, matplotlib set-up, printing results, MPI.

Every demo runs in serial and under ``mpiexec -n N``. The scene's collective calls
(``scene.run``, ``Solver.advance``, :func:`gathered`, :func:`rank_sum`) run on every rank; the
post-processing that reads particle arrays uses the gathered points on rank 0; printing,
pictures and the results JSON are rank 0's. ``main()`` returns the results dict on rank 0
and ``{}`` on the other ranks.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx._dolfinx import MPI  # noqa: E402
from gimpx.parallel import gather_points  # noqa: E402
from gimpx.points import MaterialPoints  # noqa: E402

COMM = MPI.COMM_WORLD


def is_root(comm=COMM) -> bool:
    """True on rank 0 (always in serial)."""
    return comm.rank == 0


def say(*args, comm=COMM, **kwargs) -> None:
    """``print`` on rank 0 only (flushed, so that the lines of a long run show as they come)."""
    if comm.rank == 0:
        print(*args, **kwargs, flush=True)


def gathered(owner) -> MaterialPoints | None:
    """All the particles of a Scene or Solver, sorted by id, on rank 0; None on the other
    ranks; the points themselves in serial. Collective: call it on every rank."""
    return gather_points(owner.grid.comm, owner.points)


def gathered_values(comm, ids, values):
    """Per-point ``values`` (one row per id) of every rank on rank 0, in the order of the ids
    (that of :func:`gathered`); None on the other ranks; ``values`` itself in serial.
    Collective. For a quantity that is not a point array, e.g. a state before a step."""
    if comm.size == 1:
        return values
    parts = comm.gather((np.asarray(ids), np.asarray(values)), root=0)
    if comm.rank != 0:
        return None
    order = np.argsort(np.concatenate([p[0] for p in parts]), kind="stable")
    return np.concatenate([p[1] for p in parts])[order]


def rank_sum(comm, value):
    """The sum over the ranks of a number or array (``value`` itself in serial). Collective."""
    return comm.allreduce(value, op=MPI.SUM) if comm.size > 1 else value


def prepare(out: str | Path) -> Path:
    """The output folder (made on every rank: ``exist_ok`` makes that safe)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def failure_reason(exc: Exception) -> str:
    """Why a run stopped: the cause of the last attempt of a ConvergenceError."""
    return getattr(exc, "cause", str(exc))


def save_results(out: Path, name: str, results: dict, comm=COMM) -> None:
    """``out/NAME.json``, written by rank 0."""
    if comm.rank == 0:
        (out / f"{name}.json").write_text(json.dumps(results, indent=1))


__all__ = ["COMM", "failure_reason", "gathered", "gathered_values", "is_root", "plt", "prepare",
           "rank_sum", "save_results", "say"]
