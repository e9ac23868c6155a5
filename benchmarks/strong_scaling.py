"""Strong scaling under MPI: one load step of the same scene on 1 and 2 ranks.

The scene is an elastic block under self-weight that fills its grid (so the cell blocks of the
partition hold equal numbers of particles), in 2D (uGIMP) and 3D (uGIMP), with the default
direct solver (MUMPS) and with CG + GAMG. Each configuration runs in its own
``mpiexec -n R`` process group with one compiled-kernel thread per rank (so 2 ranks use the
same 2 cores as 1 rank with 2 threads would); the time of the step by phase is the maximum
over the ranks. Printed and saved: wall time per step, speed-up t(1)/t(2), parallel
efficiency, and the 1-rank-2-threads time for comparison with shared-memory parallelism.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import BLOCK_COLUMN, block_scene, machine_info, parser, plt, save  # noqa: E402

NAME = "strong_scaling"
FULL = [(2, 256), (2, 512), (3, 24)]
QUICK = [(2, 64), (3, 10)]
SOLVERS = {"mumps": {}, "cg_gamg": {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-10}}


def child(spec: dict) -> None:
    """Run one step under the current MPI size; rank 0 prints a JSON line of timings."""
    from gimpx._dolfinx import MPI

    comm = MPI.COMM_WORLD
    warm = block_scene(spec["dim"], 4, petsc_options=SOLVERS[spec["solver"]])
    warm.run()  # compiled kernels and PETSc loaded outside the timing
    comm.barrier()
    t0 = time.perf_counter()
    scene = block_scene(spec["dim"], spec["cells"], petsc_options=SOLVERS[spec["solver"]])
    scene.validate()
    t_setup = time.perf_counter() - t0
    from gimpx.solver import Solver

    solver = Solver(scene)
    comm.barrier()
    t1 = time.perf_counter()
    solver.run()
    comm.barrier()
    t_step = time.perf_counter() - t1
    phases = {k: comm.allreduce(v, op=MPI.MAX) for k, v in sorted(solver.timer.totals.items())}
    points = comm.allreduce(scene.points.count)
    counts = comm.gather(scene.points.count, root=0)
    from gimpx.problems import column_error

    error = column_error(scene, **BLOCK_COLUMN) if scene.material.nu == 0 else None
    if comm.rank == 0:
        print("RESULT " + json.dumps({
            **spec, "ranks": comm.size, "points": points, "points_per_rank": counts,
            "setup_s": t_setup, "step_s": t_step, "phases_s": phases,
            "iterations": solver.history[-1].iterations, "error": error,
        }), flush=True)


def run(spec: dict, ranks: int, threads: int) -> dict:
    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads), "OMP_NUM_THREADS": "1"}
    mpiexec = Path(sys.executable).parent / "mpiexec"
    cmd = [str(mpiexec), "-n", str(ranks), sys.executable, __file__, "--child", json.dumps(spec)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"{cmd} failed:\n{out.stderr[-2000:]}")
    line = next(x for x in out.stdout.splitlines() if x.startswith("RESULT "))
    result = json.loads(line[len("RESULT "):])
    result["threads_per_rank"] = threads
    return result


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--child", default=None, help=argparse_hidden())
    args = p.parse_args(argv)
    if args.child is not None:
        child(json.loads(args.child))
        return 0
    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    rows = []
    for dim, cells in sizes:
        for solver in SOLVERS:
            spec = {"dim": dim, "cells": cells, "solver": solver}
            one = run(spec, 1, 1)
            two = run(spec, 2, 1)
            threads = run(spec, 1, 2)
            row = {"dim": dim, "cells": cells, "solver": solver, "points": one["points"],
                   "one_rank": one, "two_ranks": two, "one_rank_two_threads": threads,
                   "speedup": one["step_s"] / two["step_s"],
                   "efficiency": one["step_s"] / two["step_s"] / 2.0,
                   "speedup_threads": one["step_s"] / threads["step_s"]}
            rows.append(row)
            print(f"{dim}D {cells} cells ({one['points']} points) {solver:8s}: 1 rank "
                  f"{one['step_s']:.2f} s, 2 ranks {two['step_s']:.2f} s (speed-up "
                  f"{row['speedup']:.2f}, efficiency {row['efficiency']:.2f}); 1 rank x 2 "
                  f"threads {threads['step_s']:.2f} s", flush=True)
    save(args.out, NAME, machine, {"sizes": sizes, "solvers": SOLVERS,
                                   "scene": "elastic block filling its grid, nu = 0.3, uGIMP, "
                                            "2 points per cell per axis, 1 load step"},
         {"rows": rows})
    plot(rows, args.out / f"{NAME}.png")
    return 0


def argparse_hidden() -> str:
    import argparse

    return argparse.SUPPRESS


def plot(rows: list[dict], path: Path) -> None:
    phases = ["locate_basis", "material", "assembly", "solve"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    labels, x = [], 0.0
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for row in rows:
        for k, (key, tag) in enumerate((("one_rank", "1r"), ("two_ranks", "2r"),
                                        ("one_rank_two_threads", "1r2t"))):
            bottom = 0.0
            for c, phase in enumerate(phases):
                value = row[key]["phases_s"].get(phase, 0.0)
                ax.bar(x + 0.28 * k, value, 0.26, bottom=bottom, color=colours[c],
                       label=phase if x == 0 and k == 0 else None)
                bottom += value
            ax.text(x + 0.28 * k, bottom, tag, ha="center", va="bottom", fontsize=7)
        labels.append((x + 0.28, f"{row['dim']}D {row['points']:.0e}\n{row['solver']}\n"
                                 f"x{row['speedup']:.2f}"))
        x += 1.0
    ax.set_xticks([p for p, _ in labels], [t for _, t in labels], fontsize=8)
    ax.set_ylabel("time of one load step (s), max over ranks")
    ax.set_title("strong scaling: 1 rank, 2 ranks, 1 rank x 2 threads (speed-up 1r/2r below)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
