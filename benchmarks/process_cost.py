"""What a whole run costs, import and compilation included: the Hencky self-weight column.

The column of `gimpx.problems.column_problem(2, 1024, 2, scheme="cpgimp", steps=40, E=1e6,
height=50, headroom=0)` with Hencky finite strain (plane strain, one cell wide, l0 = 50,
E = 1 MPa, nu = 0, rho0 = 80, g = 10, 2 x 2 points per cell at the centres of the cell's
quarters, rollers, no empty cell above, 40 load steps, Newton's rtol 1e-9; 4096 points). Each
run is a fresh Python process that imports gimpx, builds the scene, runs it and computes the
column error sum_p |sigma_yy,p + rho0 g (l0 - Y_p)| V0_p / (rho0 g l0 sum V0_p)
(`gimpx.problems.column_error`). Measured per process: wall time and CPU time (the child's
user + system time), and inside it the time to import gimpx, the time of the run, and the
time numba spent compiling (``compile_s``, from numba's compile events; by kernel, callees
included, the eight largest in ``compile_s_by_kernel``).

- **warm**: numba's cache holds the compiled kernels (a first, untimed run fills it);
- **cold**: ``NUMBA_CACHE_DIR`` points at an empty folder, so every kernel the run calls is
  compiled in it, as on the first run after an install without ``gimpx precompile``;
- **installed**: an empty ``NUMBA_CACHE_DIR`` filled by ``gimpx precompile`` (what ``make
  install`` runs; its own wall and CPU time are recorded as ``precompile_wall_s`` /
  ``precompile_cpu_s``), then the run: the first run after ``make install``.

The kinds alternate (cold, installed, warm, cold, ...) so that a slow spell of the shared
machine falls on all. Stored in benchmarks/results/process_cost.json.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 python benchmarks/process_cost.py [--repeats 3]
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import machine_info, parser, save, set_threads

ROOT = Path(__file__).resolve().parents[1]

#: the child process: import, scene, run, error; prints one JSON line
CHILD = """
import json, time
t0 = time.perf_counter()
import dolfinx_solver  # noqa: F401  (before dolfinx and petsc4py)
from numba.core import event

compiling = []  # (name, start) of the compilations under way, outermost first
compile_s = {{}}  # wall time of each kernel's compilation, its callees' included
outermost = [0.0]  # the outermost compilations' total


class Compilations(event.Listener):
    def on_start(self, ev):
        compiling.append(time.perf_counter())

    def on_end(self, ev):
        seconds = time.perf_counter() - compiling.pop()
        name = ev.data["dispatcher"].py_func.__qualname__
        compile_s[name] = compile_s.get(name, 0.0) + seconds
        if not compiling:
            outermost[0] += seconds


event.register("numba:compile", Compilations())
import gimpx
from gimpx import problems
from gimpx.kinematics import FiniteStrain
from gimpx.solver import Solver
t1 = time.perf_counter()
problem = problems.column_problem(2, {cells}, 2, scheme="cpgimp", steps={steps}, E=1e6,
                                  height=50.0, headroom=0)
problem.scene.effects.append(FiniteStrain())
problem.scene.solver.rtol = 1e-9
solver = Solver(problem.scene)
iterations = 0
for k, factor in enumerate(problem.scene.loading.factors(), start=1):
    iterations += solver.advance(float(factor), k).iterations
error = problems.column_error(solver.points, 50.0, 80.0, 10.0)
points = int(solver.points.count)
solver.close()
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "run_s": t2 - t1, "error": error,
                  "iterations": iterations, "points": points, "compile_s": outermost[0],
                  "compile_s_by_kernel": dict(sorted(compile_s.items(),
                                                     key=lambda kv: -kv[1])[:8])}}))
"""


def _child(args: list[str], cache: str | None) -> tuple[subprocess.CompletedProcess, float,
                                                      float]:
    """Run ``python ARGS`` with gimpx on the path and, when given, ``NUMBA_CACHE_DIR``.

    Returns:
        The finished process, its wall time and its CPU (user + system) time in seconds.
    """
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True,
                          check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        raise SystemExit(f"python {' '.join(args[:3])} failed:\n{done.stderr[-2000:]}")
    return done, wall, cpu


def precompile(cache: str) -> dict:
    """``gimpx precompile`` into ``cache``: its wall and CPU time."""
    _, wall, cpu = _child(["-m", "gimpx.cli", "precompile", "--quiet"], cache)
    return {"precompile_wall_s": wall, "precompile_cpu_s": cpu}


def one_process(cells: int, steps: int, cache: str | None) -> dict:
    """Run the column in a fresh process.

    Args:
        cells: cells over the height.
        steps: load steps.
        cache: ``NUMBA_CACHE_DIR`` for the child (an empty folder: cold), or None (numba's
            own cache next to the sources: warm).

    Returns:
        The child's numbers and its wall and CPU (user + system) time in seconds.
    """
    done, wall, cpu = _child(["-c", CHILD.format(cells=cells, steps=steps)], cache)
    numbers = json.loads(done.stdout.strip().splitlines()[-1])
    numbers["wall_s"] = wall
    numbers["cpu_s"] = cpu
    return numbers


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, default=1024)
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    set_threads(args.threads or 1)
    machine = machine_info()
    cells = 64 if args.quick else args.cells
    one_process(cells, args.steps, None)  # untimed: fills numba's cache for the warm runs
    runs: dict[str, list[dict]] = {"cold": [], "installed": [], "warm": []}
    for _ in range(max(1, args.repeats)):
        with tempfile.TemporaryDirectory(prefix="gimpx-numba-cache-") as empty:
            runs["cold"].append(one_process(cells, args.steps, empty))
        with tempfile.TemporaryDirectory(prefix="gimpx-numba-cache-") as empty:
            install = precompile(empty)
            runs["installed"].append({**one_process(cells, args.steps, empty), **install})
        runs["warm"].append(one_process(cells, args.steps, None))
    out: dict = {}
    for kind, series in runs.items():
        best = min(series, key=lambda r: r["wall_s"])
        out[kind] = {**best, "wall_s_all": [r["wall_s"] for r in series],
                     "cpu_s_all": [r["cpu_s"] for r in series]}
        print(f"{kind}: {best['wall_s']:.2f} s wall, {best['cpu_s']:.2f} s CPU (import "
              f"{best['import_s']:.2f} s, run {best['run_s']:.2f} s, compiling "
              f"{best['compile_s']:.2f} s), error {best['error']:.4e}, "
              f"{best['iterations']} Newton iterations")
    for kind in ("cold", "installed"):
        ratio = {"wall": out[kind]["wall_s"] / out["warm"]["wall_s"],
                 "cpu": out[kind]["cpu_s"] / out["warm"]["cpu_s"]}
        out[f"{kind}_over_warm"] = ratio
        print(f"{kind} / warm:", {k: round(v, 2) for k, v in ratio.items()})
    print(f"gimpx precompile: {out['installed']['precompile_wall_s']:.1f} s wall, "
          f"{out['installed']['precompile_cpu_s']:.1f} s CPU")
    save(args.out, "process_cost", machine,
         {"cells": cells, "steps": args.steps, "repeats": args.repeats,
          "threads": args.threads or 1, "scheme": "cpgimp", "points_per_cell": 2,
          "E": 1e6, "height": 50.0, "density": 80.0, "g": 10.0, "rtol": 1e-9}, out)


if __name__ == "__main__":
    main()
