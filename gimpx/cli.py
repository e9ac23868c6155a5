"""The ``gimpx`` command: run a TOML scene, list and run the demos.

``gimpx run SCENE.toml --out DIR [--screenshot] [--field NAME] [--steps N] [--resume]`` runs a
scene, writing particles (VTP/PVD), grid fields, ``summary.json`` and a checkpoint to DIR, with
one progress line per load step on stderr; ``--resume`` continues an interrupted run from the
checkpoint in DIR (the PVD series and the summary go on). ``gimpx demo`` lists the demos;
``gimpx demo NAME [--out DIR] [--screenshot]`` runs one (``demos/NAME.py``, its
``main(out, screenshot)``). Invalid input ends with ``gimpx: error: <message>`` and exit code 2.
"""

from __future__ import annotations

import argparse
import ast
import difflib
import importlib.util
import os
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

import gimpx
from gimpx.errors import ConvergenceError, GimpxError

EXIT_OK = 0
EXIT_ERROR = 2


# -- progress -----------------------------------------------------------------------------------
class StepProgress:
    """The ``progress(record, n_steps)`` callback of :class:`gimpx.Solver`: one line per load
    step (step k/n, load factor, Newton iterations, final relative residual, wall time); on a
    terminal also a bar below the lines, redrawn in place."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.t0 = time.perf_counter()
        self.n_steps = 0
        self.done = 0

    def start(self, n_steps: int) -> None:
        self.t0 = time.perf_counter()
        self.n_steps = n_steps
        self._bar()

    def __call__(self, record, n_steps: int) -> None:
        self.n_steps, self.done = n_steps, record.step
        residual = record.residuals[-1] if record.residuals else float("nan")
        width = len(str(n_steps))
        line = (
            f"step {record.step:>{width}}/{n_steps}  load factor {record.load_factor:<8.4g}"
            f"  newton {record.iterations:>2}  residual {residual:.2e}"
            f"  {record.wall_time:8.2f} s"
        )
        if record.cuts:
            line += f"  ({record.cuts} cut{'s' if record.cuts > 1 else ''})"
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
        self.stream.write(f"\r\033[K[{bar}] {self.done}/{self.n_steps}  {elapsed:.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.flush()


# -- gimpx run ------------------------------------------------------------------------------------
def _rank() -> int:
    """This process's MPI rank (0 in serial); messages and pictures come from rank 0 only."""
    from gimpx._dolfinx import MPI

    return MPI.COMM_WORLD.rank


def _say(message: str, stream: TextIO | None = None) -> None:
    if _rank() == 0:
        print(message, file=sys.stderr if stream is None else stream)


def _import_plot():
    try:
        from gimpx import plot
    except ImportError as exc:
        raise GimpxError(f"--screenshot: {exc}") from exc
    return plot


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

    probe = scene.points.select(np.arange(scene.points.count) < 1)
    if not probe.state:
        probe.state = scene.material.initial_state(probe.count)
    plot.field_values(point_arrays(probe), field)


def _run_resumed(scene, path: Path, out: Path, progress: StepProgress, n_steps: int):
    """Continue the run in ``out`` from its checkpoint (the last written step)."""
    from gimpx.checkpoint import read_checkpoint, resume
    from gimpx.io import OutputWriter
    from gimpx.parallel import global_count

    read_checkpoint(out, scene.grid.comm)  # no checkpoint: fail before anything is written
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    solver = resume(scene, out, writer=writer, progress=progress)
    _say(f"gimpx: resuming {path} at step {solver.step_index}/{n_steps} "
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
    from gimpx.parallel import gather_points, global_count
    from gimpx.scene import Scene

    path = Path(args.scene)
    if not path.is_file():
        raise GimpxError(f"scene file not found: {path}")
    scene = Scene.from_toml(path)
    if args.steps is not None:
        _override_steps(scene, args.steps)
    scene.validate()  # report bad input before anything is written
    plot = None
    if args.screenshot:
        plot = _import_plot()
        _check_field(plot, scene, args.field)
    out = Path(args.out)
    progress = StepProgress() if _rank() == 0 else StepProgress(stream=open(os.devnull, "w"))
    n_steps = len(scene.loading.factors())
    t0 = time.perf_counter()
    if args.resume:
        solver = _run_resumed(scene, path, out, progress, n_steps)
    else:
        _say(f"gimpx: running {path} ({global_count(scene.grid.comm, scene.points)} points, "
             f"{n_steps} load steps) -> {out}")
        progress.start(n_steps)
        try:
            solver = scene.run(directory=out, progress=progress)
        finally:
            progress.close()
    _say(f"gimpx: {len(solver.history)} load steps completed in "
         f"{time.perf_counter() - t0:.2f} s")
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


# -- gimpx demo -----------------------------------------------------------------------------------
def demos_directory() -> Path:
    """The demos: ``$GIMPX_DEMOS`` if set, else ``demos/`` next to the gimpx package."""
    env = os.environ.get("GIMPX_DEMOS")
    return Path(env) if env else Path(gimpx.__file__).resolve().parents[1] / "demos"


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


def cmd_demo(args: argparse.Namespace) -> int:
    demos = find_demos()
    if args.name is None:
        if not demos:
            print(f"no demos in {demos_directory()}")
            return EXIT_OK
        width = max(len(n) for n in demos)
        print(f"demos in {demos_directory()} (run one with: gimpx demo NAME):")
        for name, path in demos.items():
            print(f"  {name:<{width}}  {demo_summary(path)}")
        return EXIT_OK
    if args.name not in demos:
        close = difflib.get_close_matches(args.name, list(demos), n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        available = ", ".join(demos) if demos else "(none)"
        raise GimpxError(f"unknown demo '{args.name}'.{hint} Available demos: {available}.")
    out = Path(args.out) if args.out is not None else Path("results") / args.name
    module = load_demo(args.name, demos[args.name])
    result = module.main(out=out, screenshot=bool(args.screenshot))
    return result if isinstance(result, int) and not isinstance(result, bool) else EXIT_OK


# -- entry point ----------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimpx",
        description="Implicit GIMP (generalised interpolation material point method) on "
        "FEniCSx/DOLFINx.",
    )
    parser.add_argument("--version", action="version", version=f"gimpx {gimpx.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="run a TOML scene", description="Run a TOML scene.")
    run.add_argument("scene", metavar="SCENE.toml", help="the scene file")
    run.add_argument("--out", required=True, metavar="DIR", help="output directory")
    run.add_argument("--screenshot", action="store_true",
                     help="write DIR/particles.png of the last step")
    run.add_argument("--field", default="stress_yy", metavar="NAME",
                     help="field of the screenshot (default stress_yy; e.g. von_mises, "
                     "displacement_magnitude)")
    run.add_argument("--steps", type=int, metavar="N",
                     help="N equal load steps instead of the scene's loading")
    run.add_argument("--resume", action="store_true",
                     help="continue the run in DIR from its checkpoint (the last written step)")
    run.set_defaults(func=cmd_run)

    demo = sub.add_parser("demo", help="list the demos, or run one",
                          description="List the demos, or run demo NAME.")
    demo.add_argument("name", nargs="?", metavar="NAME", help="the demo to run")
    demo.add_argument("--out", metavar="DIR", help="output directory (default results/NAME)")
    demo.add_argument("--screenshot", action="store_true", help="write pictures too")
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the gimpx command line; returns the exit code (0 success, 2 invalid input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    try:
        return args.func(args)
    except (GimpxError, ConvergenceError) as exc:
        _say(f"gimpx: error: {exc}")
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


if __name__ == "__main__":
    sys.exit(main())
