"""The ``gimpx`` command: run a TOML scene, list and run the demos and the shipped scenes.

``gimpx run SCENE [--out DIR] [--overwrite | --resume] [--screenshot] [--field NAME]
[--steps N]`` runs a scene (a TOML file, or the name of a shipped scene, see ``gimpx scenes``),
writing particles (VTP/PVD), grid fields, ``summary.json`` and a checkpoint to DIR (default: the
scene's ``[output] directory``), with one progress line per load step on stderr. A directory
that holds a run is refused unless ``--overwrite`` (its gimpx output is removed first) or
``--resume`` (the interrupted run continues from its checkpoint). ``gimpx demo`` lists the demos;
``gimpx demo NAME [--out DIR] [--overwrite] [--screenshot]`` runs one (``demos/NAME.py``, its
``main(out, screenshot)``). ``--quiet`` silences everything but errors. Invalid input ends with
one line ``gimpx: error: <message>`` and exit code 2.
"""

from __future__ import annotations

import argparse
import ast
import difflib
import importlib.resources
import importlib.util
import logging
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, TextIO

import numpy as np

import gimpx
from gimpx.errors import ConvergenceError, GimpxError

EXIT_OK = 0
EXIT_ERROR = 2

log = logging.getLogger("gimpx")


# -- progress -----------------------------------------------------------------------------------
def format_duration(seconds: float) -> str:
    """A wall time for people: ``"8.2 s"``, ``"3 min 05 s"``, ``"2 h 07 min"``.

    Args:
        seconds: a duration >= 0.

    Returns:
        The duration, rounded to what is worth reading.
    """
    if not np.isfinite(seconds):
        return "?"
    seconds = max(0.0, float(seconds))
    if seconds < 60.0:
        return f"{seconds:.1f} s"
    whole = int(round(seconds))
    if whole < 3600:
        return f"{whole // 60} min {whole % 60:02d} s"
    minutes = int(round(seconds / 60.0))
    return f"{minutes // 60} h {minutes % 60:02d} min"


class StepProgress:
    """The ``progress(record, n_steps)`` callback of :class:`gimpx.Solver`: one line per load
    step (step k/n, load factor, Newton iterations, final relative residual, wall time, time
    left); on a terminal also a bar below the lines, redrawn in place, with the time left (ETA:
    the mean wall time of the steps run so far times the steps still to run)."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.t0 = time.perf_counter()
        self.n_steps = 0
        self.done = 0
        self.step_times: list[float] = []

    def start(self, n_steps: int) -> None:
        self.t0 = time.perf_counter()
        self.n_steps = n_steps
        self._bar()

    def eta(self) -> float | None:
        """Seconds left: mean wall time of the steps so far x steps to go (None before any)."""
        if not self.step_times:
            return None
        return float(np.mean(self.step_times)) * max(self.n_steps - self.done, 0)

    def __call__(self, record, n_steps: int) -> None:
        self.n_steps, self.done = n_steps, record.step
        self.step_times.append(float(record.wall_time))
        residual = record.residuals[-1] if record.residuals else float("nan")
        width = len(str(n_steps))
        line = (
            f"step {record.step:>{width}}/{n_steps}  load factor {record.load_factor:<8.4g}"
            f"  newton {record.iterations:>2}  residual {residual:.2e}"
            f"  {record.wall_time:8.2f} s"
        )
        if record.cuts:
            line += f"  ({record.cuts} cut{'s' if record.cuts > 1 else ''})"
        left = self.eta()
        if left is not None and self.done < self.n_steps:
            line += f"  ETA {format_duration(left)}"
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(line + "\n")
        self._bar()

    def _bar(self) -> None:
        if not self.tty or self.n_steps == 0:
            return
        filled = int(round(self.width * self.done / self.n_steps))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = time.perf_counter() - self.t0
        text = f"\r\033[K[{bar}] {self.done}/{self.n_steps}  {format_duration(elapsed)}"
        left = self.eta()
        if left is not None:
            text += f"  ETA {format_duration(left)}"
        self.stream.write(text)
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.flush()


# -- messages -------------------------------------------------------------------------------------
def _rank() -> int:
    """This process's MPI rank (0 in serial); messages and pictures come from rank 0 only."""
    from gimpx._dolfinx import MPI

    return MPI.COMM_WORLD.rank


class _StderrHandler(logging.Handler):
    """Writes ``gimpx: <message>`` to the current ``sys.stderr`` (rank 0 only)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging must never end the run
            self.handleError(record)


_handler: _StderrHandler | None = None


def configure_logging(quiet: bool = False) -> None:
    """Send the ``gimpx`` logger to stderr: INFO and above (``quiet``: warnings and errors),
    on MPI rank 0 only; the library's messages then read ``gimpx: ...``."""
    global _handler
    reset_logging()
    _handler = _StderrHandler()
    _handler.setFormatter(logging.Formatter("gimpx: %(message)s"))
    level = logging.WARNING if quiet else logging.INFO
    _handler.setLevel(level if _rank() == 0 else logging.CRITICAL + 1)
    log.addHandler(_handler)
    log.setLevel(level)
    log.propagate = False


def reset_logging() -> None:
    """Remove the handler of :func:`configure_logging` (the logger as it was before)."""
    global _handler
    if _handler is not None:
        log.removeHandler(_handler)
        _handler = None
    log.setLevel(logging.NOTSET)
    log.propagate = True


def _say(message: str, stream: TextIO | None = None) -> None:
    """Print on rank 0: ``stream`` (stdout for results), else the log (stderr, INFO)."""
    if stream is None:
        log.info(message)
    elif _rank() == 0:
        print(message, file=stream)


def _import_plot():
    try:
        from gimpx import plot
    except ImportError as exc:
        raise GimpxError(f"--screenshot: {exc}") from exc
    return plot


# -- scenes ---------------------------------------------------------------------------------------
def read_scene_table(path: Path) -> dict[str, Any]:
    """The parsed TOML of a scene file, with one-line errors for every way it can fail.

    Args:
        path: the scene file.

    Returns:
        The TOML table (nothing is built yet).

    Raises:
        GimpxError: the file is missing, is a directory, cannot be read, is not UTF-8 text
            or not valid TOML.
    """
    if path.is_dir():
        raise GimpxError(f"the scene {path} is a directory: give a TOML scene file.")
    if not path.exists():
        names = ", ".join(find_scenes()) if _scenes_folder().is_dir() else ""
        hint = f" (shipped scenes, run by name: {names})" if names else ""
        raise GimpxError(f"scene file not found: {path}{hint}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise GimpxError(f"cannot read the scene {path}: {exc.strerror or exc}.") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise GimpxError(
            f"{path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}): save the "
            "scene as UTF-8."
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GimpxError(f"{path}: not valid TOML: {exc}") from exc


def _scenes_folder() -> Path:
    return demos_directory() / "scenes"


def find_scenes() -> dict[str, Path]:
    """Shipped scene name -> file, for each ``scenes/NAME.toml`` next to the demos."""
    folder = _scenes_folder()
    return {p.stem: p for p in sorted(folder.glob("*.toml"))} if folder.is_dir() else {}


def scene_summary(path: Path) -> str:
    """The first comment line of a scene file."""
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith("#"):
                return line.lstrip("#").strip()
            if line.strip():
                break
    except (OSError, UnicodeDecodeError):
        return "(cannot be read)"
    return ""


def resolve_scene(name: str) -> Path:
    """A scene file: ``name`` itself when it exists, else the shipped scene of that name."""
    path = Path(name)
    if path.exists() or path.suffix or os.sep in name:
        return path
    return find_scenes().get(name, path)


def _override_steps(scene, steps: int) -> None:
    """``steps`` equal load increments up to the scene's final load factor."""
    from gimpx.scene import Loading

    if int(steps) != steps or steps < 1:
        raise GimpxError(f"--steps must be a positive integer (got {steps}).")
    if scene.loading.factors_ is None:
        scene.loading = Loading(steps=int(steps))
    else:
        final = float(scene.loading.factors()[-1])
        scene.loading = Loading(factors_=np.linspace(0.0, final, int(steps) + 1)[1:].tolist())


def _check_field(plot, scene, field: str) -> None:
    """Fail before the run when the screenshot field does not exist for this scene."""
    from gimpx.io import point_arrays
    from gimpx.materials.dispatch import as_material, initial_state

    _, first = np.unique(scene.points.material, return_index=True)  # a point per material
    probe = scene.points.select(np.isin(np.arange(scene.points.count), first))
    if not probe.state:
        probe.state = initial_state(as_material(scene.material), probe.material)
    plot.field_values(point_arrays(probe), field)


def output_directory(out: str | None, table: dict[str, Any]) -> Path:
    """The run directory: ``--out`` if given (it overrides the scene's, and says so), else the
    scene's ``[output] directory`` (relative to the current directory)."""
    output = table.get("output", {})
    scene_dir = output.get("directory") if isinstance(output, dict) else None
    if scene_dir is not None and not isinstance(scene_dir, str):
        raise GimpxError(f"[output] directory must be a path in quotes (got {scene_dir!r}).")
    if out is not None:
        if scene_dir and Path(scene_dir) != Path(out):
            _say(f"--out {out} overrides the scene's [output] directory = {scene_dir!r}")
        return Path(out)
    if not scene_dir:
        raise GimpxError(
            "no output directory: give --out DIR, or set directory = \"DIR\" in the scene's "
            "[output] table."
        )
    return Path(scene_dir)


# -- gimpx run ------------------------------------------------------------------------------------
def _run_resumed(scene, path: Path, out: Path, progress: StepProgress, n_steps: int):
    """Continue the run in ``out`` from its checkpoint (the last written step)."""
    from gimpx.checkpoint import read_checkpoint, resume
    from gimpx.io import OutputWriter
    from gimpx.parallel import global_count

    read_checkpoint(out, scene.grid.comm)  # no checkpoint: fail before anything is written
    scene.output.directory = str(out)
    writer = OutputWriter(scene, checkpoint=scene.output.checkpoint)
    solver = resume(scene, out, writer=writer, progress=progress,
                    report=lambda note: _say(f"gimpx: {note}", sys.stdout))
    _say(f"resuming {path} at step {solver.step_index}/{n_steps} "
         f"({global_count(scene.grid.comm, scene.points)} points) -> {out}")
    progress.start(n_steps)
    progress.done = solver.step_index
    try:
        solver.run()
    finally:
        progress.close()
        writer.close(solver)
    return solver


def cmd_run(args: argparse.Namespace) -> int:
    from gimpx._dolfinx import MPI
    from gimpx.parallel import gather_points, global_count
    from gimpx.rundir import check_run_directory, check_run_size, prepare_run_directory, scene_size
    from gimpx.scene import Scene

    if args.steps is not None and args.steps < 1:
        raise GimpxError(f"--steps must be a positive integer (got {args.steps}).")
    comm = MPI.COMM_WORLD
    path = resolve_scene(args.scene)
    table = read_scene_table(path)
    out = output_directory(args.out, table)
    mode = "resume" if args.resume else "overwrite" if args.overwrite else "new"
    check_run_directory(out, mode, comm)  # nothing is touched yet
    size = scene_size(table, args.steps)
    if size is not None:
        check_run_size(*size)  # before the grid and the points are allocated
    scene = Scene.from_dict(table)
    scene.name = path.stem
    if args.steps is not None:
        _override_steps(scene, args.steps)
    scene.validate()  # report bad input before anything is written
    plot = None
    if args.screenshot:
        plot = _import_plot()
        _check_field(plot, scene, args.field)
    prepare_run_directory(out, mode, comm)
    quiet = args.quiet or _rank() != 0
    progress = StepProgress(stream=open(os.devnull, "w") if quiet else None)
    n_steps = len(scene.loading.factors())
    t0 = time.perf_counter()
    if args.resume:
        solver = _run_resumed(scene, path, out, progress, n_steps)
    else:
        _say(f"running {path} ({global_count(scene.grid.comm, scene.points)} points, "
             f"{n_steps} load steps) -> {out}")
        progress.start(n_steps)
        try:
            solver = scene.run(directory=out, progress=progress)
        finally:
            progress.close()
    _say(f"{len(solver.history)} load steps completed in "
         f"{format_duration(time.perf_counter() - t0)}")
    _say(str(out / "particles.pvd"), sys.stdout)
    _say(str(out / "summary.json"), sys.stdout)
    if plot is not None:
        everyone = gather_points(scene.grid.comm, solver.points)
        if _rank() == 0:
            png = out / "particles.png"
            plotter = plot.plot_points(everyone, field=args.field, screenshot=png,
                                       title=f"{scene.name}: {args.field}",
                                       show_grid=scene.grid)
            plotter.close()
            print(png)
    return EXIT_OK


def cmd_safety(args: argparse.Namespace) -> int:
    """``gimpx safety SCENE``: the factor of safety by strength reduction
    (:func:`gimpx.safety.factor_of_safety`), written to DIR/safety.json with the mechanism
    picture DIR/safety_mechanism.png."""
    from gimpx.safety import factor_of_safety, write_safety
    from gimpx.scene import Scene

    path = resolve_scene(args.scene)
    table = read_scene_table(path)
    out = Path(args.out) if args.out else Path("results") / f"{path.stem}_safety"
    scene = Scene.from_dict(table)
    scene.name = path.stem
    scene.output.directory = None
    if args.steps is not None:
        _override_steps(scene, args.steps)
    scene.validate()  # report bad input before any trial

    def progress(trial) -> None:
        state = "stable" if trial.stable else f"fails ({trial.reason})"
        _say(f"  F = {trial.F:.4f}: {state}, {trial.steps} steps, {trial.wall_time:.1f} s")

    _say(f"strength reduction of {path} (tolerance {args.tolerance:g})")
    result = factor_of_safety(scene, lower=args.lower, upper=args.upper,
                              tolerance=args.tolerance, control=args.control,
                              runaway=args.runaway,
                              progress=None if args.quiet or _rank() != 0 else progress)
    files = write_safety(result, out, picture=not args.no_picture) if _rank() == 0 else {}
    _say(f"factor of safety F = {result.factor:.4f} (fails at {result.failed_at:.4f}, "
         f"{len(result.trials)} trials)", sys.stdout)
    for name in files.values():
        _say(str(name), sys.stdout)
    return EXIT_OK


def cmd_scenes(args: argparse.Namespace) -> int:
    scenes = find_scenes()
    if not scenes:
        print(f"no scenes in {_scenes_folder()}")
        return EXIT_OK
    width = max(len(n) for n in scenes)
    print(f"scenes in {_scenes_folder()} (run one with: gimpx run NAME --out DIR):")
    for name, path in scenes.items():
        print(f"  {name:<{width}}  {scene_summary(path)}")
    return EXIT_OK


def cmd_precompile(args: argparse.Namespace) -> int:
    """``gimpx precompile``: compile every kernel into numba's cache (:mod:`gimpx.precompile`),
    one line per warm-up scene."""
    from gimpx.precompile import precompile

    quiet = getattr(args, "quiet", False)
    if not quiet:
        print("gimpx: compiling the kernels into numba's cache (once per install; "
              "about a minute)", flush=True)
    t0 = time.perf_counter()

    def report(warmup) -> None:
        if not quiet:
            note = f" (stopped early: {warmup.failed})" if warmup.failed else ""
            print(f"  {warmup.seconds:6.1f} s  {warmup.name}{note}", flush=True)

    precompile(report)
    if not quiet:
        print(f"gimpx: kernels compiled in {time.perf_counter() - t0:.0f} s", flush=True)
    return EXIT_OK


# -- gimpx demo -----------------------------------------------------------------------------------
def demos_directory() -> Path:
    """The demos: ``$GIMPX_DEMOS`` if set, else the installed ``gimpx.demos`` package (a
    ``pip install``), else ``demos/`` next to the gimpx package (a source checkout)."""
    env = os.environ.get("GIMPX_DEMOS")
    if env:
        return Path(env)
    try:
        spec = importlib.util.find_spec("gimpx.demos")
    except ImportError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        installed = Path(str(importlib.resources.files("gimpx.demos")))
        if installed.is_dir():
            return installed
    return Path(gimpx.__file__).resolve().parents[1] / "demos"


def find_demos(directory: Path | None = None) -> dict[str, Path]:
    """Demo name -> file, for each ``NAME.py`` in the directory not starting with '_'."""
    directory = demos_directory() if directory is None else Path(directory)
    if not directory.is_dir():
        raise GimpxError(
            f"no demos directory at {directory}; set GIMPX_DEMOS to the folder of the demos."
        )
    return {p.stem: p for p in sorted(directory.glob("*.py")) if not p.name.startswith("_")}


def demo_summary(path: Path) -> str:
    """The first line of the module docstring (read without importing the demo)."""
    try:
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    except (SyntaxError, UnicodeDecodeError, OSError):
        return "(cannot be read)"
    lines = (doc or "").strip().splitlines()
    return lines[0].strip() if lines else ""


def load_demo(name: str, path: Path):
    """Import the demo file as a module (its directory goes on sys.path for shared helpers)."""
    folder = str(path.parent.resolve())
    if folder not in sys.path:
        sys.path.insert(0, folder)
    module_name = f"gimpx_demo_{name}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise GimpxError(f"cannot import the demo file {path}.")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(module_name, None)
        raise
    if not callable(getattr(module, "main", None)):
        raise GimpxError(f"the demo {path} has no main(out, screenshot) function.")
    return module


def write_notebook(demo: Path, target: Path, overwrite: bool = False) -> int:
    """Write the demo script ``demo`` (jupytext percent format) as the notebook ``target``.

    Args:
        demo: the demo's ``.py`` file.
        target: the ``.ipynb`` to write (refused if it exists, unless ``overwrite``).
        overwrite: replace an existing file.

    Returns:
        The exit code (0).

    Raises:
        GimpxError: jupytext missing, or ``target`` exists.
    """
    try:
        import jupytext
    except ImportError:
        raise GimpxError("writing a notebook needs jupytext: pip install 'gimpx[docs]' (or "
                         "pip install jupytext).") from None
    if target.suffix != ".ipynb":
        raise GimpxError(f"the notebook file must end in .ipynb (got {target}).")
    if target.exists() and not overwrite:
        raise GimpxError(f"{target} exists: choose another file or add --overwrite.")
    notebook = jupytext.read(demo, fmt="py:percent")
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                       "language": "python"}
    jupytext.write(notebook, target, fmt="ipynb")
    _say(str(target), sys.stdout)
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from gimpx._dolfinx import MPI
    from gimpx.rundir import check_run_directory, prepare_run_directory

    demos = find_demos()
    if args.name is None:
        if not demos:
            print(f"no demos in {demos_directory()}")
            return EXIT_OK
        width = max(len(n) for n in demos)
        print(f"demos in {demos_directory()} (run one with: gimpx demo NAME):")
        for name, path in demos.items():
            print(f"  {name:<{width}}  {demo_summary(path)}")
        scenes = find_scenes()
        if scenes:
            print(f"scenes (run one with: gimpx run NAME --out DIR): {', '.join(scenes)}")
        return EXIT_OK
    if args.name not in demos:
        close = difflib.get_close_matches(args.name, list(demos), n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        if args.name in find_scenes():
            hint = f" '{args.name}' is a scene: run it with gimpx run {args.name} --out DIR."
        available = ", ".join(demos) if demos else "(none)"
        raise GimpxError(f"unknown demo '{args.name}'.{hint} Available demos: {available}.")
    if args.notebook is not None:
        return write_notebook(demos[args.name], Path(args.notebook or f"{args.name}.ipynb"),
                              overwrite=args.overwrite)
    out = Path(args.out) if args.out is not None else Path("results") / args.name
    mode = "overwrite" if args.overwrite else "new"
    flags = {"resume": ""}  # a demo always starts from the beginning
    check_run_directory(out, mode, MPI.COMM_WORLD, flags)
    module = load_demo(args.name, demos[args.name])
    prepare_run_directory(out, mode, MPI.COMM_WORLD, flags)
    result = module.main(out=out, screenshot=bool(args.screenshot))
    return result if isinstance(result, int) and not isinstance(result, bool) else EXIT_OK


# -- entry point ----------------------------------------------------------------------------------
class UsageError(GimpxError):
    """A command-line usage mistake (unknown option, missing argument)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one ``gimpx: error:`` line (exit 2)."""

    def error(self, message: str):
        raise UsageError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="gimpx",
        description="Implicit GIMP (generalised interpolation material point method) on "
        "FEniCSx/DOLFINx.",
        epilog="Run a shipped scene by name, e.g. 'gimpx run column_2d --out results/column' "
        "(list them with 'gimpx scenes'); list the demos with 'gimpx demo'.",
    )
    parser.add_argument("--version", action="version", version=f"gimpx {gimpx.__version__}")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="print errors only (no progress, no messages)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    quiet = _Parser(add_help=False)
    quiet.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="print errors only (no progress, no messages)")

    run = sub.add_parser("run", help="run a TOML scene (a file, or a shipped scene's name)",
                         description="Run a TOML scene: a file, or the name of a shipped "
                         "scene (see 'gimpx scenes').", parents=[quiet])
    run.add_argument("scene", metavar="SCENE", help="the scene file, or a shipped scene's name")
    run.add_argument("--out", metavar="DIR",
                     help="output directory (default: the scene's [output] directory)")
    again = run.add_mutually_exclusive_group()
    again.add_argument("--overwrite", action="store_true",
                       help="replace the run that DIR holds (its gimpx output is removed first)")
    again.add_argument("--resume", action="store_true",
                       help="continue the run in DIR from its checkpoint (the last written step)")
    run.add_argument("--screenshot", action="store_true",
                     help="write DIR/particles.png of the last step")
    run.add_argument("--field", default="stress_yy", metavar="NAME",
                     help="field of the screenshot (default stress_yy; e.g. von_mises, "
                     "displacement_magnitude)")
    run.add_argument("--steps", type=int, metavar="N",
                     help="N equal load steps instead of the scene's loading")
    run.set_defaults(func=cmd_run)

    safety = sub.add_parser(
        "safety", help="the factor of safety of a scene by strength reduction",
        description="The factor of safety by strength reduction: the scene is run with c and "
        "tan(phi) (von Mises: sigma_y) divided by F, bisecting F until its loading (its "
        "gravity) no longer converges; writes DIR/safety.json and DIR/safety_mechanism.png.",
        parents=[quiet])
    safety.add_argument("scene", metavar="SCENE", help="the scene file, or a shipped scene's "
                        "name")
    safety.add_argument("--out", metavar="DIR",
                        help="output directory (default results/NAME_safety)")
    safety.add_argument("--lower", type=float, default=1.0, metavar="F",
                        help="the first trial F (default 1; halved until stable)")
    safety.add_argument("--upper", type=float, metavar="F",
                        help="a trial F expected to fail (default: 1.5 times the stable one)")
    safety.add_argument("--tolerance", type=float, default=0.01, metavar="TOL",
                        help="relative width of the final bracket (default 0.01)")
    safety.add_argument("--control", type=float, nargs="+", metavar="X",
                        help="reference position of the control point (default: the point "
                        "that moves most)")
    safety.add_argument("--runaway", type=float, metavar="RATIO",
                        help="a trial also fails when the control point moves RATIO times "
                        "more than in the first stable trial")
    safety.add_argument("--steps", type=int, metavar="N",
                        help="N equal load steps instead of the scene's loading")
    safety.add_argument("--no-picture", action="store_true",
                        help="do not draw the mechanism")
    safety.set_defaults(func=cmd_safety)

    scenes = sub.add_parser("scenes", help="list the shipped scenes (run one: gimpx run NAME)",
                            description="List the scenes that ship with gimpx.")
    scenes.set_defaults(func=cmd_scenes)

    warm = sub.add_parser("precompile", help="compile the kernels ahead of the first run",
                          description="Compile gimpx's kernels into numba's cache by running "
                          "small scenes (make install does it once), so that the first run "
                          "does not pay for the compilation.", parents=[quiet])
    warm.set_defaults(func=cmd_precompile)

    demo = sub.add_parser("demo", help="list the demos, or run one",
                          description="List the demos, or run demo NAME.", parents=[quiet])
    demo.add_argument("name", nargs="?", metavar="NAME", help="the demo to run")
    demo.add_argument("--out", metavar="DIR", help="output directory (default results/NAME)")
    demo.add_argument("--overwrite", action="store_true",
                      help="replace the gimpx run that DIR holds")
    demo.add_argument("--screenshot", action="store_true", help="write pictures too")
    demo.add_argument("--notebook", metavar="FILE", nargs="?", const="",
                      help="write the demo as a Jupyter notebook (default NAME.ipynb) instead "
                           "of running it")
    demo.set_defaults(func=cmd_demo)
    return parser


def _error(message: str) -> None:
    if _rank() == 0:
        text = " ".join(str(message).split())  # one line
        print(f"gimpx: error: {text}", file=sys.stderr)


def _report_unused(options, petsc: dict[str, str]) -> None:
    """Warn of command-line PETSc options the run never read (misspelt, or for another
    solver type), as PETSc's -options_left does, with the closest known name."""
    import difflib

    from gimpx.solver.linear import KNOWN_OPTIONS

    for name in petsc:
        if options.used(name):
            continue
        key = name.removeprefix("gimpx_")
        close = difflib.get_close_matches(key, KNOWN_OPTIONS, n=1)
        hint = f" Did you mean -gimpx_{close[0]}?" if close else ""
        log.warning("the PETSc option -%s was not used by the run: it is misspelt or does not "
                    "apply to the solver types chosen.%s", name, hint)


def _split_petsc_options(argv: list[str]) -> tuple[list[str], dict[str, str]]:
    """Separate PETSc options with the ``gimpx_`` prefix (``-gimpx_ksp_type cg``, as in
    FEniCSx programs) from the command line: (the other arguments, option -> value)."""
    from gimpx.solver.linear import command_line_options

    petsc = command_line_options(["gimpx", *argv])
    rest, skip = [], False
    for i, token in enumerate(argv):
        if skip:
            skip = False
            continue
        if token.startswith("-gimpx_"):
            skip = bool(petsc.get(token[1:])) and i + 1 < len(argv)
            continue
        rest.append(token)
    return rest, petsc


def main(argv: list[str] | None = None) -> int:
    """Run the gimpx command line; returns the exit code (0 success, 2 invalid input)."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    argv, petsc = _split_petsc_options(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    except UsageError as exc:
        _error(str(exc))
        return EXIT_ERROR
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    configure_logging(quiet=args.quiet)
    from gimpx.memory import keep_freed_memory

    keep_freed_memory()  # each load step's arrays reuse the last step's pages (gimpx.memory)
    from gimpx._dolfinx import PETSc

    options = PETSc.Options()
    for name, value in petsc.items():  # the FEniCSx way: above the scene's petsc_options
        options[name] = value
    try:
        code = args.func(args)
        _report_unused(options, petsc)
        return code
    except (GimpxError, ConvergenceError) as exc:
        _error(str(exc))
        return EXIT_ERROR
    except OSError as exc:  # a file system failure during the run (disk full, removed folder)
        where = f" ({exc.filename})" if exc.filename else ""
        _error(f"{exc.strerror or exc}{where}: check that the output directory is writable "
               "and has space.")
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("gimpx: interrupted", file=sys.stderr)
        return 130
    except Exception:  # a bug on one rank: abort them all rather than leave the others waiting
        from gimpx._dolfinx import MPI

        if MPI.COMM_WORLD.size > 1:
            import traceback

            traceback.print_exc()
            MPI.COMM_WORLD.Abort(1)
        raise
    finally:
        for name in petsc:
            options.delValue(name)
        reset_logging()


if __name__ == "__main__":
    sys.exit(main())
