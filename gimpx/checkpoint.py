"""Checkpoints of a run: restart from the last completed load step.

A checkpoint is the complete state of a :class:`gimpx.Solver` at the end of a load step:
every particle array (:attr:`gimpx.MaterialPoints.ARRAYS`) and internal variable, the step
index, the load factor and path parameter, the step history (:class:`gimpx.solver.StepRecord`)
and the output's PVD entries. The grid increment is not stored: the grid is reset after every
step (seed sec. 2.2), so nothing on the grid carries over from one step to the next.

Layout, in ``DIR/checkpoint/``::

    points_00007.npz       particle arrays after step 7 (``points_00007.r1.npz`` ... per MPI rank)
    checkpoint.json        step index, load factor, history, PVD entries, file names and SHA-256

The index also holds a canonical description of the scene (:func:`describe_scene`: gimpx
version, grid, method, material and effects with their parameters, load path, solver and output
settings). Resuming compares it with the scene given (:func:`check_unchanged`) and refuses any
change that makes the continued run another one, naming each changed key with both values;
output and solver settings and load steps after the completed ones may change (and are stated).

A checkpoint written on N ranks resumes on any number of ranks: every rank reads all the
particle files and keeps the particles in the cells it owns.

Writing is crash-safe: each file is written under a temporary name, flushed to disk and renamed
over its final name (``os.replace`` is atomic on POSIX). ``checkpoint.json`` is renamed last and
is the commit point: until it names the new step, the previous checkpoint (its ``.npz`` is only
deleted afterwards) stays the valid one. A process killed at any instant leaves either the old
or the new checkpoint, never a mixture; the SHA-256 of every ``.npz`` is checked on reading.

:class:`gimpx.io.OutputWriter` writes a checkpoint every time it writes a step (every
``output.every`` steps and the last); ``gimpx run SCENE --out DIR --resume`` continues from it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import io
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.files import atomic_write, dumps_lines, fsync_directory
from gimpx.points import MaterialPoints
from gimpx.solver import Solver, StepRecord

CHECKPOINT_DIR = "checkpoint"
INDEX_NAME = "checkpoint.json"
FORMAT = "gimpx-checkpoint"
VERSION = 1
_STATE_PREFIX = "state:"
_ARRAY_LIMIT = 64  # numeric arrays longer than this are described by their SHA-256

log = logging.getLogger("gimpx")


@dataclass
class Checkpoint:
    """What :func:`read_checkpoint` returns: the solver state after ``step_index`` steps."""

    step_index: int
    load_factor: float
    path: float
    history: list[StepRecord]
    pvd_entries: list[tuple[float, str]]
    arrays: dict[str, npt.NDArray]
    state: dict[str, npt.NDArray]
    reactions: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)
    timer: dict[str, float] = field(default_factory=dict)
    wall_time_total: float = 0.0
    resumed_from: list[int] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    description: dict[str, Any] = field(default_factory=dict)
    initial_step: StepRecord | None = None


def checkpoint_directory(directory: str | Path) -> Path:
    """The checkpoint folder of an output directory (or the folder itself if it is one)."""
    directory = Path(directory)
    if (directory / INDEX_NAME).is_file() and not (directory / CHECKPOINT_DIR).is_dir():
        return directory
    return directory / CHECKPOINT_DIR


def _json_default(value):
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to a checkpoint")


def _points_payload(points: MaterialPoints) -> bytes:
    arrays = {name: np.ascontiguousarray(getattr(points, name)) for name in points.ARRAYS}
    for name, value in points.state.items():
        arrays[_STATE_PREFIX + name] = np.ascontiguousarray(value)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _scene_meta(solver: Solver) -> dict:
    scene, grid = solver.scene, solver.grid
    return {
        "name": scene.name,
        "dim": grid.dim,
        "grid": {"lower": grid.lower.tolist(), "spacing": grid.spacing.tolist(),
                 "cells": grid.cells.tolist()},
        "scheme": scene.scheme,
        "material": type(scene.material).__name__,
        "finite_strain": bool(scene.finite_strain),
        "move_points": bool(scene.move_points),
        "points": int(grid.comm.allreduce(solver.points.count)),
        "steps": int(len(scene.loading.factors())),
        "ranks": int(grid.comm.size),
    }


def write_checkpoint(
    directory: str | Path,
    solver: Solver,
    entries: list[tuple[float, str]] | None = None,
    wall_time_total: float | None = None,
    resumed_from: list[int] | None = None,
    durable: bool = True,
) -> Path:
    """Write the solver's state after its last completed step to ``directory/checkpoint``.

    ``entries`` (the PVD series), ``wall_time_total`` and ``resumed_from`` default to those of
    ``solver.writer`` when it has them. Returns the path of ``checkpoint.json``. Collective
    under MPI: every rank writes its own particles, rank 0 the index.

    The write is atomic against a killed process in any case; ``durable`` (default) also
    fsyncs the files and the folder, so that the checkpoint survives a crash of the machine
    (a power cut) too, at the price of a few disk flushes per checkpoint.
    """
    from gimpx import __version__

    writer = solver.writer
    if entries is None:
        entries = list(getattr(writer, "entries", []))
    if wall_time_total is None:
        elapsed = getattr(writer, "elapsed", None)
        wall_time_total = float(elapsed()) if callable(elapsed) else 0.0
    if resumed_from is None:
        resumed_from = list(getattr(writer, "resumed_from", []))
    comm = solver.grid.comm
    folder = checkpoint_directory(directory) if comm.rank == 0 else None
    folder = Path(comm.bcast(None if folder is None else str(folder), root=0))
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    step = int(solver.step_index)
    suffix = "" if comm.size == 1 else f".r{comm.rank}"
    name = f"points_{step:05d}{suffix}.npz"
    payload = _points_payload(solver.points)
    atomic_write(folder / name, payload, durable)
    mine = {"rank": comm.rank, "name": name, "bytes": len(payload),
            "sha256": hashlib.sha256(payload).hexdigest(), "count": solver.points.count}
    files = comm.gather(mine, root=0)
    meta = _scene_meta(solver)  # collective
    if comm.rank == 0:
        index = {
            "format": FORMAT,
            "version": VERSION,
            "gimpx": __version__,
            "step_index": step,
            "load_factor": float(solver.load_factor),
            "path": float(solver.path),
            "history": [dataclasses.asdict(r) for r in solver.history],
            "initial_step": (None if solver.initial_step is None
                             else dataclasses.asdict(solver.initial_step)),
            "reactions": {k: np.asarray(v).tolist() for k, v in solver.reactions.items()},
            "pvd_entries": [[float(t), str(f)] for t, f in entries],
            "timer": {k: float(v) for k, v in solver.timer.totals.items()},
            "wall_time_total": float(wall_time_total),
            "resumed_from": [int(k) for k in resumed_from],
            "arrays": list(MaterialPoints.ARRAYS),
            "state": sorted(solver.points.state),
            "scene": meta,
            "description": describe_scene(solver.scene),
            "files": files,
        }
        text = dumps_lines(json.loads(json.dumps(index, default=_json_default)))
        atomic_write(folder / INDEX_NAME, text.encode(), durable)
        if durable:
            fsync_directory(folder)
        keep = {f["name"] for f in files}
        stale = [*folder.glob("points_*.npz"), *folder.glob(".*.tmp")]  # older steps, leftovers
        for old in stale:
            if old.name not in keep:
                old.unlink(missing_ok=True)
    comm.barrier()
    return folder / INDEX_NAME


def read_checkpoint(directory: str | Path, comm=None) -> Checkpoint:
    """Read the checkpoint of an output directory (or of a checkpoint folder).

    Raises GimpxError when there is none, when it is not a gimpx checkpoint, or when a particle
    file is missing or does not match its SHA-256 (a damaged checkpoint). The particles of every
    rank that wrote it are returned, sorted by id (whatever the number of ranks reading it).
    """
    if comm is None:
        from gimpx._dolfinx import MPI

        comm = MPI.COMM_WORLD
    folder = checkpoint_directory(directory)
    index_path = folder / INDEX_NAME
    if not index_path.is_file():
        raise GimpxError(
            f"no checkpoint in {Path(directory)} (expected {index_path}): run the scene without "
            "--resume to start it, or give the output directory of an earlier run."
        )
    try:
        index = json.loads(index_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GimpxError(f"{index_path} cannot be read as a checkpoint: {exc}") from exc
    if not isinstance(index, dict) or index.get("format") != FORMAT:
        raise GimpxError(f"{index_path} is not a gimpx checkpoint.")
    if index.get("version") != VERSION:
        raise GimpxError(
            f"{index_path} has checkpoint version {index.get('version')}; this gimpx reads "
            f"version {VERSION}. Restart the run without --resume."
        )
    required = ("step_index", "load_factor", "path", "history", "pvd_entries", "reactions",
                "arrays", "files", "scene")
    missing = [key for key in required if key not in index]
    if missing:
        raise GimpxError(f"{index_path} is incomplete (it lacks {missing}); restart the run "
                         "without --resume.")
    pieces = [_read_points_file(folder / entry["name"], entry, index, index_path)
              for entry in index["files"]]
    keys = pieces[0].keys()
    if any(piece.keys() != keys for piece in pieces):
        raise GimpxError(f"the particle files of {index_path} hold different arrays; restart "
                         "the run without --resume.")
    loaded = {k: np.concatenate([piece[k] for piece in pieces]) for k in keys}
    order = np.argsort(loaded["ids"], kind="stable")
    loaded = {k: v[order] for k, v in loaded.items()}
    arrays = {k: v for k, v in loaded.items() if not k.startswith(_STATE_PREFIX)}
    state = {k[len(_STATE_PREFIX):]: v for k, v in loaded.items() if k.startswith(_STATE_PREFIX)}
    names = {f.name for f in dataclasses.fields(StepRecord)}
    history = [StepRecord(**{k: v for k, v in r.items() if k in names})
               for r in index["history"]]
    initial = index.get("initial_step")
    initial = None if not initial else StepRecord(
        **{k: v for k, v in initial.items() if k in names})
    return Checkpoint(
        step_index=int(index["step_index"]),
        load_factor=float(index["load_factor"]),
        path=float(index["path"]),
        history=history,
        pvd_entries=[(float(t), str(f)) for t, f in index["pvd_entries"]],
        arrays=arrays,
        state=state,
        reactions={k: np.asarray(v, dtype=float) for k, v in index["reactions"].items()},
        timer={k: float(v) for k, v in index.get("timer", {}).items()},
        wall_time_total=float(index.get("wall_time_total", 0.0)),
        resumed_from=[int(k) for k in index.get("resumed_from", [])],
        meta=index.get("scene") or {},
        description=index.get("description") or {},
        initial_step=initial,
    )


def _read_points_file(npz: Path, entry: dict, index: dict, index_path: Path) -> dict:
    """The arrays of one rank's particle file, its SHA-256 checked."""
    try:
        payload = npz.read_bytes()
    except OSError as exc:
        raise GimpxError(f"the checkpoint file {npz} is missing: {exc}") from exc
    if hashlib.sha256(payload).hexdigest() != entry["sha256"]:
        raise GimpxError(
            f"the checkpoint file {npz} is damaged (its SHA-256 does not match "
            f"{index_path}); restart the run without --resume."
        )
    with np.load(io.BytesIO(payload), allow_pickle=False) as data:
        loaded = {k: data[k] for k in data.files}
    missing = [name for name in index["arrays"] if name not in loaded]
    if missing:
        raise GimpxError(f"the checkpoint file {npz} lacks the particle arrays {missing}.")
    return loaded


# -- what the scene was -------------------------------------------------------------------------
#: Keys of :func:`describe_scene` whose change cannot alter the completed steps: where and how
#: often to write, and how the remaining steps are solved (a failed run may be resumed with
#: more Newton iterations or step cuts, a looser rtol or another linear solver).
ACCEPTED_PREFIXES = ("output.", "solver.")


def _qualified_name(obj: Any) -> str:
    module = getattr(obj, "__module__", None) or ""
    name = getattr(obj, "__qualname__", None) or type(obj).__qualname__
    return f"{module}.{name}" if module else name


def _plain(value: Any, depth: int = 0) -> Any:
    """A canonical JSON value: numbers as floats, bools, strings, None, lists, tables with
    sorted keys; callables by qualified name; long numeric arrays by SHA-256; other objects as
    their type and public parameters."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating):
        return float(value)
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.size > _ARRAY_LIMIT:
        data = np.ascontiguousarray(value, dtype=np.float64)
        return f"sha256:{hashlib.sha256(data.tobytes()).hexdigest()}"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v, depth + 1) for v in value]
    if isinstance(value, dict):
        order = sorted(value, key=lambda k: (k != "type", str(k)))  # the type first
        return {str(k): _plain(value[k], depth + 1) for k in order}
    if callable(value):
        return f"callable {_qualified_name(value)}"
    if depth < 3 and hasattr(value, "__dict__"):
        return {"type": type(value).__qualname__, **_parameters(value, depth + 1)}
    return f"<{type(value).__qualname__}>"


def _parameters(obj: Any, depth: int = 0) -> dict[str, Any]:
    """The public parameters of a material, effect or setting: its attributes named like its
    constructor's arguments, and its other public attributes that are plain numbers, flags or
    names (caches and derived arrays are left out)."""
    attributes = {k: v for k, v in vars(obj).items() if not k.startswith("_")}
    try:
        names = [p for p in inspect.signature(type(obj).__init__).parameters if p != "self"]
    except (TypeError, ValueError):
        names = []
    scalar = (bool, str, int, float, np.integer, np.floating, type(None))
    keep = {k for k in attributes if k in names or isinstance(attributes[k], scalar)}
    return {k: _plain(attributes[k], depth) for k in sorted(keep)}


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict) and value:
        for key, inner in value.items():
            _flatten(f"{prefix}.{key}", inner, out)
    else:
        out[prefix] = value


def describe_scene(scene) -> dict[str, Any]:
    """A canonical, flat description of what determines a run of ``scene``.

    Built from public attributes only, so that it serves TOML scenes (whose keys are the
    constructor arguments, defaults included) and scenes built in Python alike: the gimpx
    version, grid (lower, upper, cells), scheme and point motion, the material and every effect
    (type and parameters; callables by qualified name), the load path, the solver and output
    settings. The particles are compared through the checkpoint's own arrays (ids, reference
    positions, masses, reference volumes), see :func:`scene_changes`.

    Args:
        scene: a :class:`gimpx.Scene`.

    Returns:
        ``{key: value}`` with keys like ``"material.E"`` or ``"effects[2].value"`` and JSON
        values (numbers as floats).
    """
    from gimpx import __version__

    grid = scene.grid
    raw: dict[str, Any] = {
        "gimpx": __version__,
        "grid": {"dim": grid.dim, "lower": grid.lower, "upper": grid.upper, "cells": grid.cells},
        "method": {"scheme": scene.scheme, "move_points": scene.move_points,
                   "finite_strain": bool(scene.finite_strain)},
        "material": {"type": type(scene.material).__qualname__,
                     **_parameters(scene.material)},
        "effects": {"count": len(scene.effects)},
        "loading": {"factors": scene.loading.factors()},
        "solver": _parameters(scene.solver),
        "output": _parameters(scene.output),
    }
    for i, effect in enumerate(scene.effects):
        raw[f"effects[{i}]"] = {"type": type(effect).__qualname__, **_parameters(effect)}
    if scene.loading.control is not None:
        raw["loading"]["control"] = _parameters(scene.loading.control)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        _flatten(key, _plain(value), out)
    return json.loads(json.dumps(out))  # exactly what a checkpoint reads back


def _show(value: Any) -> str:
    if value is _MISSING:
        return "(none)"
    if isinstance(value, list) and len(value) > 6:
        head = ", ".join(_show(v) for v in value[:3])
        return f"[{head}, ... ({len(value)} entries)]"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, str):
        return value if value.startswith(("callable ", "sha256:")) else repr(value)
    return repr(value)


_MISSING = object()


def _same(a: Any, b: Any) -> bool:
    return a is not _MISSING and b is not _MISSING and a == b


def scene_changes(scene, checkpoint: Checkpoint) -> tuple[list[str], list[str]]:
    """What changed in ``scene`` since ``checkpoint`` was written, split by consequence.

    Collective under MPI (the particle comparison), with the same result on every rank.

    Args:
        scene: the validated scene to resume.
        checkpoint: what :func:`read_checkpoint` returned.

    Returns:
        ``(refused, accepted)``: one ``"key old -> new"`` entry per changed key. Accepted are
        the output and solver settings and load steps after the last completed one (the
        completed steps having followed the same load factors); every other change is
        refused.
    """
    before = checkpoint.description
    now = describe_scene(scene)
    refused: list[str] = []
    accepted: list[str] = []
    done = int(checkpoint.step_index)
    for key in [*now, *(k for k in before if k not in now)]:
        old, new = before.get(key, _MISSING), now.get(key, _MISSING)
        if key == "loading.factors":
            old = [] if old is _MISSING else list(old)
            new = list(new)
            if len(new) < done or not np.allclose(old[:done], new[:done], rtol=1e-12,
                                                  atol=1e-300):
                refused.append(f"loading.factors of the {done} completed steps "
                               f"{_show(old[:done])} -> {_show(new[:done])} (the completed "
                               "steps followed other load factors)")
            elif old != new:
                accepted.append(f"loading.factors after the completed step {done}: "
                                f"{_show(old[done:])} -> {_show(new[done:])}")
            continue
        if _same(old, new):
            continue
        entry = f"{key} {_show(old)} -> {_show(new)}"
        (accepted if key.startswith(ACCEPTED_PREFIXES) else refused).append(entry)
    refused += _particle_changes(scene, checkpoint)
    return refused, accepted


def _particle_changes(scene, checkpoint: Checkpoint) -> list[str]:
    """Material indices, masses and reference volumes of the particles (ids and reference
    positions are checked by :func:`check_compatible`)."""
    points, arrays, comm = scene.points, checkpoint.arrays, scene.grid.comm
    if any(name not in arrays for name in ("ids", "mass", "volume0")):
        return []
    ids = np.sort(scene.global_ids)
    if not np.array_equal(arrays["ids"], ids):
        return []  # other particles altogether: check_compatible says so
    mine = np.searchsorted(arrays["ids"], points.ids)
    changes = []
    if "material" in arrays:
        moved = int(np.sum(arrays["material"][mine] != points.material))
        moved = comm.allreduce(moved) if comm.size > 1 else moved
        if moved:
            changes.append(f"points.material (the material of {moved} point(s)) changed")
    for name in ("mass", "volume0"):
        theirs, ours = arrays[name][mine], getattr(points, name)
        differ = not np.allclose(theirs, ours, rtol=1e-12, atol=0.0)
        if comm.allreduce(int(differ)):
            old = float(np.sum(arrays[name]))
            new = float(comm.allreduce(float(np.sum(ours))))
            label = "mass" if name == "mass" else "volume"
            changes.append(f"points.{name} (total {label}) {old:.6g} -> {new:.6g}")
    return changes


def check_unchanged(scene, checkpoint: Checkpoint,
                    report: Callable[[str], None] | None = None) -> None:
    """Refuse to resume a scene changed in a way that alters the run; state accepted changes.

    Args:
        scene: the validated scene to resume.
        checkpoint: what :func:`read_checkpoint` returned (one without a scene description,
            written by an older gimpx, is checked by :func:`check_compatible` only).
        report: called with one line per accepted change (default: the ``gimpx`` logger).

    Raises:
        GimpxError: one line naming every refused change with its old and new value.
    """
    if not checkpoint.description:
        return
    refused, accepted = scene_changes(scene, checkpoint)
    if refused:
        raise GimpxError(
            f"the scene changed since the checkpoint: {', '.join(refused)}; rerun without "
            "--resume (add --overwrite to replace the old run)"
        )
    say = report if report is not None else log.info
    for entry in accepted:
        say(f"accepted change since the checkpoint (it cannot alter the completed steps): "
            f"{entry}")


def check_compatible(scene, checkpoint: Checkpoint) -> None:
    """Raise GimpxError when the checkpoint was not written by a run of this scene.

    The grid, scheme, material type, kinematics, the particles (ids and reference positions)
    must agree, and the path parameter of each completed step must equal the scene's loading
    there (more steps may follow: a run can be extended).
    """
    meta, grid = checkpoint.meta, scene.grid
    where = "the checkpoint"

    def refuse(what: str) -> GimpxError:
        return GimpxError(
            f"{where} does not belong to this scene: {what}. Resume with the scene that wrote "
            "it, or run without --resume to start again."
        )

    g = meta.get("grid", {})
    same_grid = (
        meta.get("dim") == grid.dim
        and np.array_equal(g.get("cells"), grid.cells.tolist())
        and np.allclose(g.get("lower"), grid.lower, rtol=1e-12, atol=0.0)
        and np.allclose(g.get("spacing"), grid.spacing, rtol=1e-12, atol=0.0)
    )
    if not same_grid:
        raise refuse(
            f"its grid is {g} in {meta.get('dim')}D, the scene's is lower "
            f"{grid.lower.tolist()}, spacing {grid.spacing.tolist()}, cells {grid.cells.tolist()}"
        )
    for key, ours in (("scheme", scene.scheme), ("material", type(scene.material).__name__),
                      ("finite_strain", bool(scene.finite_strain)),
                      ("move_points", bool(scene.move_points))):
        if meta.get(key) != ours:
            raise refuse(f"its {key} is {meta.get(key)!r}, the scene's {ours!r}")
    points, arrays = scene.points, checkpoint.arrays
    ids = np.sort(scene.global_ids)
    if arrays["ids"].shape != ids.shape or not np.array_equal(arrays["ids"], ids):
        raise refuse(f"it holds {arrays['ids'].size} points, the scene {ids.size} (or "
                     "other point ids)")
    mine = np.searchsorted(arrays["ids"], points.ids)  # this rank's points in the checkpoint
    differ = not np.allclose(arrays["x0"][mine], points.x0, rtol=0.0,
                             atol=1e-12 * float(np.max(grid.spacing)))
    if grid.comm.allreduce(int(differ)):
        raise refuse("the reference positions X0 of its points differ from the scene's")
    factors = scene.loading.factors()
    done = checkpoint.step_index
    if done > factors.size:
        raise refuse(f"it has {done} completed steps, the scene's loading only {factors.size}")
    recorded = np.array([r.path for r in checkpoint.history[:done]], dtype=float)
    if recorded.size != done or not np.allclose(recorded, factors[:done], rtol=1e-12,
                                                atol=1e-300):
        raise refuse("its completed steps followed other load factors than the scene's "
                     "loading (was --steps changed?)")


def restore(solver: Solver, checkpoint: Checkpoint) -> Solver:
    """Put the checkpoint's state into ``solver`` (built on the same scene); returns it. Each
    rank keeps the checkpoint's particles in the cells it owns."""
    grid = solver.grid
    arrays = checkpoint.arrays
    mine = grid.owner_of(arrays["x"]) == grid.comm.rank
    points = MaterialPoints(**{name: np.array(arrays[name][mine], copy=True)
                               for name in MaterialPoints.ARRAYS if name in arrays})
    points.state = {k: np.array(v[mine], copy=True) for k, v in checkpoint.state.items()}
    solver.points = solver.scene.points = points
    solver.step_index = checkpoint.step_index
    solver.load_factor = checkpoint.load_factor
    solver.path = checkpoint.path
    solver.history = list(checkpoint.history)
    solver.initial_step = checkpoint.initial_step
    solver.reactions = {k: np.array(v, copy=True) for k, v in checkpoint.reactions.items()}
    solver.timer.totals.clear()
    solver.timer.totals.update(checkpoint.timer)
    solver.increment.x.array[:] = 0.0
    return solver


def resume(scene, directory: str | Path, writer=None, progress=None,
           report: Callable[[str], None] | None = None) -> Solver:
    """A Solver for ``scene`` restored to the last completed step of the checkpoint in
    ``directory``, so that ``solver.run()`` continues with the next step.

    The scene is validated first, and the checkpoint checked to belong to it: the scene must
    not have changed since (:func:`check_unchanged`; only output and solver settings and load
    steps after the completed ones may) and the particles must be the same
    (:func:`check_compatible`).

    Args:
        scene: the scene of the interrupted run.
        directory: its output directory (or its checkpoint folder).
        writer: a :class:`gimpx.io.OutputWriter` that continues the PVD series and
            ``summary.json`` of the interrupted run.
        progress: the progress callback of the solver.
        report: called with one line per accepted change (default: the ``gimpx`` logger).

    Returns:
        The restored solver.

    Raises:
        GimpxError: no readable checkpoint, or one of another (or a changed) scene.
    """
    run = scene.validate()
    checkpoint = read_checkpoint(directory, run.grid.comm)
    check_unchanged(run, checkpoint, report)
    check_compatible(run, checkpoint)
    solver = restore(Solver(run, writer=writer, progress=progress), checkpoint)
    if writer is not None:
        writer.restore(checkpoint)
    log.debug("resumed %s at step %d", directory, solver.step_index)
    return solver
