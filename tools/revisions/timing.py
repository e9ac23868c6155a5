#!/usr/bin/env python
"""Time gimpx load steps of two trees in one run, alternating their subprocesses.

    python timing.py --before TREE_A --after TREE_B --repeat 5 \
        [--cases column,block,softbar,finite] [--out timing.json] [--threads N]

Each measurement is one subprocess (the running interpreter, cwd=TREE, PYTHONPATH=TREE,
NUMBA_CACHE_DIR private per tree, PYTHONDONTWRITEBYTECODE=1) that imports gimpx, runs a
small copy of the case (over gimpx.kernels' 2000-point threshold, so the compiled path)
through all its steps to load the compiled kernels, PETSc and MUMPS, then builds the case,
runs its untimed first step(s) and times the remaining load steps with solver.advance.
Per timed step: wall time, process CPU time (time.process_time: all the threads of the
process; it is not inflated by waiting for a core, so on a loaded machine it is the steadier
measure when the numba threads do not spin, e.g. with --threads 1), Newton iterations
(solver.history[-1].iterations) and the increase of every phase of solver.timer.totals
(wall time). Only public names are used (gimpx.Solver,
gimpx.Scene, scene.validate, solver.advance, solver.timer.totals, solver.history,
gimpx.problems), so internal renames do not matter; a phase that does not exist in a tree
is reported as missing.

Order: for each repeat and case the two trees run back to back, before first on even
repeats and after first on odd ones (drift of the machine load cancels). Reported per case:
the minimum over the repeats and the spread (max - min) / min of: the wall and the CPU time
per timed step ("step", "step cpu"), the least wall time per Newton iteration of a single
timed step ("step/iter best"), the set-up (validate + Solver), per phase the phase time per
Newton iteration over the timed steps ("PHASE/iter", and "4 phases/iter" their sum) and of
the least disturbed single step ("PHASE/iter best"); the ratio after/before of the minima;
the 1-minute load average (os.getloadavg) at the start and end of the run and around every
subprocess.

Cases:
  column   2D uGIMP elastic self-weight column, problems.self_weight_column(2, 10000,
           points_per_cell=2, steps=5): 40000 points; step 1 untimed, steps 2-5 timed
  block    2D von Mises block in plane-strain compression (smooth platens, as
           demos/compression_block.build_scene), uGIMP, E = 1e3, 50 x 50 cells, 2 x 2 points
           per cell: 10000 points; load factors (delta / delta_y) 0.5 untimed, then 1.5, 2,
           3, 4 timed (all plastic)
  softbar  1D gradient-plasticity softening bar, problems.softening_bar(2560, gradient=True:
           c of from_band_width(1, -50)), 4 points per cell: 10240 points, 25 steps; steps 1-16
           untimed, 17-22 timed (peak load at step 18, softening from step 19)
  finite   2D cpGIMP self-weight column with gimpx.FiniteStrain (E = 2.5e4: 12 % settlement
           at the end), self_weight_column(2, 2500, scheme="cpgimp", steps=8): 10000
           points; step 1 untimed, steps 2-5 timed
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PYTHON = sys.executable  # the interpreter running this script (the project venv)
HERE = Path(__file__).resolve().parent
#: logs and numba caches of the runs (outside the trees and the repository)
WORK = Path(tempfile.gettempdir()) / "gimpx-revisions"
PHASES = ("locate_basis", "material", "assembly", "solve")
CASES = ("column", "block", "softbar", "finite")


# ------------------------------------------------------------------------------------------
# the cases (child side)
# ------------------------------------------------------------------------------------------
def block_scene(cells: int, factors, E: float = 1e3):
    """demos/compression_block.build_scene with scheme ugimp, nu 0.3, sigma_y 1, 2x2 ppc."""
    import numpy as np

    import gimpx

    nu, sigma_y, height = 0.3, 1.0, 1.0
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, height], [cells, cells])
    points = gimpx.MaterialPoints.seed(grid, 2, 0.0)
    delta_y = height * (1 - nu * nu) * sigma_y / np.sqrt(1 - nu + nu * nu) / E
    effects = [gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "roller"),
               gimpx.Dirichlet(1, height, "displacement", components=[1], value=-delta_y)]
    return gimpx.Scene(grid=grid, points=points, material=gimpx.VonMises(E, nu, sigma_y),
                       effects=effects, scheme="ugimp",
                       loading=gimpx.Loading(factors_=list(factors)), name="block")


def case_spec(case: str, small: bool):
    """(scene, number of untimed first steps)."""
    import gimpx
    from gimpx import problems

    if case == "column":
        return problems.self_weight_column(2, 600 if small else 10000, points_per_cell=2,
                                           steps=5), 1
    if case == "block":
        return block_scene(24 if small else 50, (0.5, 1.5, 2.0, 3.0, 4.0)), 1
    if case == "softbar":
        scene = problems.softening_bar(640 if small else 2560, gradient=True)
        if small:  # the same path, fewer steps: elastic, then past the peak
            f = scene.loading.factors()
            scene.loading = gimpx.Loading(factors_=[float(f[15]), *map(float, f[16:21])])
            return scene, 0
        return scene, 16
    if case == "finite":
        scene = problems.self_weight_column(2, 600 if small else 2500, scheme="cpgimp",
                                            E=2.5e4, steps=8)
        scene.effects.append(gimpx.FiniteStrain())
        return scene, 1
    raise KeyError(case)


def timed_steps(case: str) -> tuple[int, int]:
    """(first timed step index, last timed step index), 1-based, of the full case."""
    return {"column": (2, 5), "block": (2, 5), "softbar": (17, 22), "finite": (2, 5)}[case]


def child(case: str, result: str) -> int:
    import numpy as np

    t_import = time.perf_counter()
    import gimpx

    t_import = time.perf_counter() - t_import
    # warm-up: the small copy through its steps (compiled kernels, PETSc, MUMPS)
    t0 = time.perf_counter()
    small, _ = case_spec(case, small=True)
    s = gimpx.Solver(small.validate())
    factors = small.loading.factors()
    last = min(len(factors), 6)
    for k in range(1, last + 1):
        s.advance(float(factors[k - 1]), k)
    warm = time.perf_counter() - t0

    scene, _ = case_spec(case, small=False)
    t0 = time.perf_counter()
    scene.validate()
    solver = gimpx.Solver(scene)
    setup = time.perf_counter() - t0
    factors = scene.loading.factors()
    first, final = timed_steps(case)
    steps = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(1, final + 1):
            before = dict(solver.timer.totals)
            c0 = time.process_time()
            t0 = time.perf_counter()
            solver.advance(float(factors[k - 1]), k)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
            after = dict(solver.timer.totals)
            if k < first:
                continue
            record = solver.history[-1]
            steps.append({"step": k, "wall": wall, "cpu": cpu,
                          "iterations": int(record.iterations),
                          "cuts": int(getattr(record, "cuts", 0)),
                          "phases": {p: after.get(p, 0.0) - before.get(p, 0.0)
                                     for p in after}})
    out = {"case": case, "points": int(scene.points.count), "import": t_import,
           "warm_up": warm, "setup": setup, "steps": steps,
           "numba_threads": _numba_threads()}
    Path(result).write_text(json.dumps(out))
    return 0


def _numba_threads():
    try:
        import numba

        return int(numba.get_num_threads())
    except Exception:  # noqa: BLE001
        return None


# ------------------------------------------------------------------------------------------
# the parent
# ------------------------------------------------------------------------------------------
def summarise(m: dict) -> dict:
    """Per measurement: time per timed step, and per phase the time per Newton iteration."""
    steps = m["steps"]
    n_steps = len(steps)
    iters = sum(s["iterations"] for s in steps)
    phases = sorted({p for s in steps for p in s["phases"]})
    out = {"step": sum(s["wall"] for s in steps) / n_steps, "iterations": iters,
           "step cpu": sum(s.get("cpu", 0.0) for s in steps) / n_steps,
           "step/iter best": min(s["wall"] / max(s["iterations"], 1) for s in steps),
           "setup": m["setup"]}
    for p in phases:
        out[f"{p}/iter"] = sum(s["phases"].get(p, 0.0) for s in steps) / max(iters, 1)
    core = [p for p in PHASES if p in phases]
    out["4 phases/iter"] = sum(out[f"{p}/iter"] for p in core) if core else None
    for p in core:  # the least disturbed step: min over the steps of phase / iterations
        out[f"{p}/iter best"] = min(s["phases"].get(p, 0.0) / max(s["iterations"], 1)
                                    for s in steps)
    return out


def run_one(tree: Path, case: str, tag: str, rep: int, env_extra: dict, logs: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               NUMBA_CACHE_DIR=str(WORK / "numba_cache" / f"timing_{tag}_{tree.name}"),
               MPLBACKEND="Agg", **env_extra)
    result = logs / f"{case}_{tag}_{rep}.json"
    result.unlink(missing_ok=True)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    with open(logs / f"{case}_{tag}_{rep}.log", "w") as log:
        proc = subprocess.run([PYTHON, str(Path(__file__).resolve()), "--child", case,
                               "--result", str(result)], cwd=tree, env=env, stdout=log,
                              stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    if proc.returncode != 0 or not result.exists():
        return {"error": f"exit code {proc.returncode}, see {logs}/{case}_{tag}_{rep}.log",
                "load": [load0, load1], "process_wall": wall}
    m = json.loads(result.read_text())
    m["summary"] = summarise(m)
    m["load"] = [load0, load1]
    m["process_wall"] = wall
    return m


def table(results: dict, cases, labels=("before", "after")) -> str:
    lines = []
    head = (f"{'case':8s} {'quantity':22s} {labels[0] + ' min':>12s} {'spread':>7s} "
            f"{labels[1] + ' min':>12s} {'spread':>7s} {'after/before':>12s}")
    lines += [head, "-" * len(head)]
    for case in cases:
        per = {}
        for side in ("before", "after"):
            ok = [m["summary"] for m in results[case][side] if "summary" in m]
            per[side] = ok
        keys = []
        for side in per:
            for s in per[side]:
                keys += [k for k in s if k not in keys and k != "iterations"]
        order = (["step", "step cpu", "step/iter best", "setup"]
                 + [f"{p}/iter" for p in PHASES] + ["4 phases/iter"]
                 + [f"{p}/iter best" for p in PHASES])
        keys = [k for k in order if k in keys] + sorted(k for k in keys if k not in order)
        iters = {side: sorted({s["iterations"] for s in per[side]}) for side in per}
        for key in keys:
            cells = []
            mins = {}
            for side in ("before", "after"):
                vals = [s[key] for s in per[side] if s.get(key) is not None]
                if vals:
                    mins[side] = min(vals)
                    spread = (max(vals) - min(vals)) / min(vals) if min(vals) > 0 else 0.0
                    cells += [f"{1e3 * min(vals):10.2f}ms", f"{100 * spread:6.1f}%"]
                else:
                    cells += [f"{'missing':>12s}", f"{'':>7s}"]
            ratio = (mins["after"] / mins["before"]
                     if "after" in mins and "before" in mins and mins["before"] > 0 else None)
            ratio_s = f"{ratio:12.3f}" if ratio is not None else f"{'-':>12s}"
            lines.append(f"{case:8s} {key:22s} {cells[0]:>12s} {cells[1]:>7s} {cells[2]:>12s} "
                         f"{cells[3]:>7s} {ratio_s}")
        lines.append(f"{case:8s} {'Newton its (timed)':22s} {str(iters['before']):>20s} "
                     f"{str(iters['after']):>20s}")
    return "\n".join(lines)


def git_rev(tree: Path) -> str:
    try:
        rev = subprocess.run(["git", "-C", str(tree), "rev-parse", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout.strip()
        return rev + (" (with uncommitted changes)" if dirty else "")
    except (subprocess.CalledProcessError, FileNotFoundError):
        return "unknown"


def parent(args) -> int:
    before, after = Path(args.before).resolve(), Path(args.after).resolve()
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        sys.exit(f"timing: unknown case(s) {bad}; known: {', '.join(CASES)}")
    out = Path(args.out).resolve()
    logs = WORK / "logs" / f"timing_{out.stem}"
    logs.mkdir(parents=True, exist_ok=True)
    env_extra = {} if args.threads is None else {"NUMBA_NUM_THREADS": str(args.threads)}
    trees = {"before": before, "after": after}
    results = {c: {"before": [], "after": []} for c in cases}
    meta = {"before": str(before), "after": str(after), "repeat": args.repeat,
            "before_revision": git_rev(before), "after_revision": git_rev(after),
            "cases": cases, "threads": args.threads,
            "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "loadavg_start": os.getloadavg()}
    t_start = time.perf_counter()
    print(f"load average at start: {meta['loadavg_start']}", flush=True)
    for rep in range(args.repeat):
        for case in cases:
            order = ("before", "after") if rep % 2 == 0 else ("after", "before")
            for side in order:
                m = run_one(trees[side], case, side, rep, env_extra, logs)
                results[case][side].append(m)
                if "summary" in m:
                    s = m["summary"]
                    msg = (f"step {1e3 * s['step']:8.1f} ms, its {s['iterations']}, "
                           f"assembly/iter {1e3 * s.get('assembly/iter', float('nan')):7.1f} ms")
                else:
                    msg = m["error"]
                print(f"rep {rep} {case:8s} {side:6s} {msg}  load {m['load'][0]:.2f}"
                      f"->{m['load'][1]:.2f}  ({m['process_wall']:.1f} s)", flush=True)
                out.write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    meta["loadavg_end"] = os.getloadavg()
    meta["before_revision_end"] = git_rev(before)
    meta["after_revision_end"] = git_rev(after)
    meta["total_wall_s"] = time.perf_counter() - t_start
    meta["finished"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    text = table(results, cases)
    meta["table"] = text
    out.write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    print()
    for side, tree in (("before", before), ("after", after)):
        if meta[f"{side}_revision_end"] != meta[f"{side}_revision"]:
            print(f"WARNING: {tree} changed during the run: {meta[f'{side}_revision']} at the "
                  f"start, {meta[f'{side}_revision_end']} at the end")
    print(f"before = {before} {meta['before_revision']}\nafter  = {after} "
          f"{meta['after_revision']}\nrepeats {args.repeat}, times are minima over "
          f"the repeats, spread = (max - min) / min")
    print(text)
    print(f"load average (1 min) at start {meta['loadavg_start'][0]:.2f}, at end "
          f"{meta['loadavg_end'][0]:.2f}; total {meta['total_wall_s']:.0f} s -> {out}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", help="the reference tree")
    parser.add_argument("--after", help="the changed tree")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--out", default="timing.json")
    parser.add_argument("--threads", type=int, default=None,
                        help="NUMBA_NUM_THREADS for the subprocesses (default: numba's)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args.child, args.result)
    if not args.before or not args.after:
        parser.error("--before and --after are required")
    return parent(args)


if __name__ == "__main__":
    sys.exit(main())
