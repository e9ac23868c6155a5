"""Particles under MPI: ownership, migration, and errors every rank agrees on.

Each rank owns the particles whose centre lies in a cell it owns (``BackgroundGrid.owner_of``).
A scene may be built with the same points on every rank (seeding is deterministic): they are
then filtered to the owned ones. After every converged load step the particles that moved into
another rank's cell travel there with all their arrays and internal state (:func:`migrate`);
their ``ids`` survive, so results can be compared across rank counts. In serial every function
here returns its input.
"""

from __future__ import annotations

import hashlib
from contextlib import contextmanager

import numpy as np

from gimpx.errors import ConvergenceError, GimpxError
from gimpx.grid import BackgroundGrid
from gimpx.points import MaterialPoints


def _fingerprint(points: MaterialPoints) -> str:
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(points.ids).tobytes())
    digest.update(np.ascontiguousarray(points.x).tobytes())
    return digest.hexdigest()


def is_replicated(comm, points: MaterialPoints) -> bool:
    """True when every rank holds the same points (same ids and positions)."""
    if comm.size == 1:
        return False
    prints = comm.allgather(_fingerprint(points))
    return len(set(prints)) == 1


def distribute(grid: BackgroundGrid, points: MaterialPoints) -> MaterialPoints:
    """The points this rank owns: a replicated set is filtered, a distributed one migrated."""
    comm = grid.comm
    if comm.size == 1:
        return points
    if is_replicated(comm, points):
        mine = points.select(grid.owner_of(points.x) == comm.rank)
        return _sorted(mine)
    return migrate(grid, points)


def migrate(grid: BackgroundGrid, points: MaterialPoints) -> MaterialPoints:
    """Send every particle to the owner of the cell holding its centre (all arrays and state
    travel together); the result is sorted by id. Collective."""
    comm = grid.comm
    if comm.size == 1:
        return points
    destination = grid.owner_of(points.x)
    leaving = destination != comm.rank
    if comm.allreduce(int(leaving.sum())) == 0:
        return points
    keys = sorted(points.state)
    outgoing = []
    for rank in range(comm.size):
        if rank == comm.rank:
            outgoing.append(None)
            continue
        mask = destination == rank
        if not mask.any():
            outgoing.append(None)
            continue
        outgoing.append(_message(points.select(mask), keys))
    incoming = comm.alltoall(outgoing)
    kept = _message(points.select(~leaving), keys)
    return _join([kept, *(m for m in incoming if m is not None)], keys)


def _message(points: MaterialPoints, keys: list[str]) -> tuple[dict, dict]:
    """A point set as plain arrays (what MPI sends): (particle arrays, state)."""
    return ({k: getattr(points, k) for k in MaterialPoints.ARRAYS},
            {k: points.state[k] for k in keys})


def _join(messages: list[tuple[dict, dict]], keys: list[str]) -> MaterialPoints:
    """One point set from several messages, ids kept, sorted by id."""
    out = MaterialPoints(**{k: np.concatenate([m[0][k] for m in messages])
                            for k in MaterialPoints.ARRAYS})
    out.state = {k: np.concatenate([m[1][k] for m in messages]) for k in keys}
    return _sorted(out)


def _sorted(points: MaterialPoints) -> MaterialPoints:
    order = np.argsort(points.ids, kind="stable")
    if np.all(order == np.arange(order.size)):
        return points
    out = MaterialPoints(**{k: getattr(points, k)[order] for k in MaterialPoints.ARRAYS})
    out.state = {k: v[order] for k, v in points.state.items()}
    return out


def global_count(comm, points: MaterialPoints) -> int:
    """The number of particles over all ranks."""
    return int(comm.allreduce(points.count)) if comm.size > 1 else points.count


def points_per_cell(grid: BackgroundGrid, points: MaterialPoints) -> float:
    """The mean number of particles per occupied cell over every rank (collective)."""
    occupied = np.unique(grid.flat_cell_of(points.x)).size
    comm = grid.comm
    n_points, n_cells = comm.allreduce(points.count), comm.allreduce(occupied)
    return n_points / max(n_cells, 1)


def gather_points(comm, points: MaterialPoints, root: int = 0) -> MaterialPoints | None:
    """All particles on ``root`` (sorted by id), None elsewhere; the points themselves in serial."""
    if comm.size == 1:
        return points
    keys = sorted(points.state)
    messages = comm.gather(_message(points, keys), root=root)
    return _join(messages, keys) if comm.rank == root else None


def agree(comm, error: Exception | None) -> None:
    """Raise the same error on every rank when any rank has one (the lowest rank's), so that an
    error found by one rank never leaves the others waiting in a collective call."""
    if comm.size == 1:
        if error is not None:
            raise error
        return
    reports = comm.allgather(None if error is None else (type(error).__name__, str(error)))
    first = next((r for r in reports if r is not None), None)
    if first is None:
        return
    if error is not None:
        raise error
    kind = ConvergenceError if first[0] == "ConvergenceError" else GimpxError
    raise kind(first[1])


@contextmanager
def collectively(comm):
    """Run a block that makes no collective calls; a GimpxError or ConvergenceError raised in it
    on any rank is raised on all ranks at the end of the block."""
    error = None
    try:
        yield
    except (GimpxError, ConvergenceError) as exc:
        error = exc
    agree(comm, error)
