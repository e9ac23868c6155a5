#!/usr/bin/env python
"""Fingerprint the results of a gimpx tree: every demo and a set of solver runs.

    python fingerprint.py --tree PATH --out FILE.json [--only NAMES] [--timeout SECONDS]

Each case runs in its own subprocess (the running interpreter, cwd=PATH,
PYTHONPATH=PATH, a private NUMBA_CACHE_DIR so that nothing is written into the tree's numba
cache, PYTHONDONTWRITEBYTECODE=1). Case names: ``demo:NAME`` (demos/NAME.py) and
``run:NAME`` (the solver runs below); ``--only`` takes a comma-separated list of names, with
or without the ``demo:``/``run:`` prefix.

Per demo: the dict returned by ``main(out=<tmpdir>, screenshot=False, **kwargs)`` flattened
to numbers / lists of numbers / strings (wall times, timings and paths dropped); from every
``summary.json`` under the out dir, per step: load_factor, iterations, residuals, reactions,
cuts, active_nodes; from the last ``particles/step_*.vtp`` of every particles folder, per
point array: n, sum, sum of |x|, sum of squares, max |x| (float64).

Per solver run: per step load_factor, iterations, residuals, reactions, cuts, active_nodes
(``solver.history``) and the same point-array statistics of ``gimpx.io.point_arrays``.

The demo settings (reduced where the full demo takes more than ~2 minutes) are in
DEMO_SETTINGS and are recorded in the output ("meta"."settings"), so that a later run on
another tree uses the same ones (this file is the single source of the settings).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PYTHON = sys.executable  # the interpreter running this script (the project venv)
HERE = Path(__file__).resolve().parent
#: logs and numba caches of the runs (outside the trees and the repository)
WORK = Path(tempfile.gettempdir()) / "gimpx-revisions"

#: per demo: "kwargs" passed to main() (only where main accepts them), "attrs" module-level
#: names overridden after import (Python expressions evaluated in the module's namespace),
#: "why": the reason. Demos not listed run in full.
DEMO_SETTINGS: dict[str, dict] = {
    "shear_band": {
        "kwargs": {"grids": [10], "end": 0.0098},
        "why": ("full demo (grids 10, 20, 30 to a top displacement of 1.58e-2, gradient and "
                "local, with moving points and finite strain) is far over the 2-minute limit; "
                "the 10 x 20 pair to 9.8e-3 (the demo's comparison point) keeps both models, "
                "the peak, 7 steps past it and the band measurement"),
    },
}

#: the solver runs (run:NAME): small versions of the cases of timing.py plus the effects that
#: the demos reach only partly (B-bar, traction, indirect control, finite-strain plasticity)
RUNS = ("column2d_ugimp", "column2d_cpgimp", "column2d_mpm", "column3d_ugimp",
        "block_vm_ugimp", "block_vm_hardening_bbar", "softbar_gradient",
        "softbar_gradient_moving", "softbar_local", "softbar_gradient_indirect",
        "pointload_indirect_mpm", "finite_column_cpgimp", "finite_block_vm", "traction_block",
        # over gimpx.kernels.SMALL (2000) points: the compiled (numba) path
        "large_column2d_ugimp", "large_column2d_mpm", "large_column3d_ugimp",
        "large_block_vm_ugimp", "large_block_vm_bbar_mpm", "large_softbar_gradient",
        "large_finite_column_cpgimp", "large_finite_block_vm")

DROP_KEY = re.compile(
    r"^(time|times|step_time|step_times|phases|wall_time|wall_times|wall_time_total|"
    r"wall_time_by_phase|elapsed|seconds|machine|timings?|timer)$|_time$|_times$|_seconds$")
PATH_KEY = re.compile(r"(^|_)(path|paths|file|files|dir|directory|out|output)$")


# ------------------------------------------------------------------------------------------
# flattening
# ------------------------------------------------------------------------------------------
def _is_number(x) -> bool:
    import numpy as np

    return x is None or isinstance(x, (bool, int, float, np.integer, np.floating, np.bool_))


def _num(x):
    if x is None:
        return None
    return float(x)


def flatten(obj, prefix: str, values: dict, strings: dict, replace: dict) -> None:
    """Numbers -> float, lists of numbers -> lists of float, strings kept (paths masked),
    nested dicts / lists -> dotted / indexed keys; wall times and paths dropped."""
    import numpy as np

    if isinstance(obj, dict):
        for k, v in obj.items():
            k = str(k)
            if DROP_KEY.search(k) or PATH_KEY.search(k):
                continue
            flatten(v, f"{prefix}.{k}" if prefix else k, values, strings, replace)
        return
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biuf":
            values[prefix] = [_num(x) for x in obj.ravel().tolist()]
            if obj.ndim > 1:
                strings[prefix + ".shape"] = str(list(obj.shape))
            return
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        if all(_is_number(x) for x in obj):
            values[prefix] = [_num(x) for x in obj]
            return
        for i, v in enumerate(obj):
            flatten(v, f"{prefix}[{i}]", values, strings, replace)
        return
    if _is_number(obj):
        values[prefix] = _num(obj)
        return
    if isinstance(obj, (str, Path)):
        s = str(obj)
        for old, new in replace.items():
            s = s.replace(old, new)
        strings[prefix] = s
        return
    strings[prefix] = f"<object {type(obj).__name__}>"


def array_stats(arrays: dict, prefix: str, values: dict) -> None:
    import numpy as np

    for name in sorted(arrays):
        a = np.asarray(arrays[name], dtype=np.float64).ravel()
        key = f"{prefix}.{name}"
        values[key + ".n"] = float(a.size)
        values[key + ".sum"] = float(np.sum(a))
        values[key + ".sumabs"] = float(np.sum(np.abs(a)))
        values[key + ".sumsq"] = float(np.sum(a * a))
        values[key + ".maxabs"] = float(np.max(np.abs(a))) if a.size else 0.0


def history_values(history, prefix: str, values: dict) -> None:
    for i, r in enumerate(history):
        p = f"{prefix}.steps[{i}]"
        values[p + ".step"] = float(r.step)
        values[p + ".load_factor"] = float(r.load_factor)
        values[p + ".iterations"] = float(r.iterations)
        values[p + ".residuals"] = [float(x) for x in r.residuals]
        values[p + ".cuts"] = float(r.cuts)
        values[p + ".active_nodes"] = float(r.active_nodes)
        for name in sorted(r.reactions):
            values[f"{p}.reactions.{name}"] = [float(x) for x in r.reactions[name]]


def read_vtp(path: Path) -> dict:
    try:
        from gimpx.io import read_vtp_arrays

        return read_vtp_arrays(path)
    except ImportError:  # parse it ourselves
        import base64

        import numpy as np

        out = {}
        for m in re.finditer(r'<DataArray type="(\w+)" Name="([^"]+)" NumberOfComponents='
                             r'"(\d+)" format="binary">([^<]*)</DataArray>', path.read_text()):
            raw = base64.b64decode(m.group(4))[8:]
            out[m.group(2)] = np.frombuffer(raw, dtype=np.int64 if m.group(1) == "Int64"
                                            else np.float64)
        return out


def output_values(out: Path, values: dict, strings: dict) -> None:
    """summary.json steps and the last particle file of every particles folder under out."""
    for summary in sorted(out.rglob("summary.json")):
        rel = summary.relative_to(out).as_posix()
        data = json.loads(summary.read_text())
        p = f"summary[{rel}]"
        strings[p + ".status"] = str(data.get("status"))
        for key in ("points", "dofs", "grid_cells"):
            if key in data:
                v = data[key]
                values[f"{p}.{key}"] = [float(x) for x in v] if isinstance(v, list) else float(v)
        for i, s in enumerate(data.get("steps", [])):
            q = f"{p}.steps[{i}]"
            for key in ("step", "load_factor", "iterations", "cuts", "active_nodes"):
                if key in s:
                    values[f"{q}.{key}"] = float(s[key])
            values[q + ".residuals"] = [float(x) for x in s.get("residuals", [])]
            for name in sorted(s.get("reactions", {})):
                values[f"{q}.reactions.{name}"] = [float(x) for x in s["reactions"][name]]
    folders = sorted({f.parent for f in out.rglob("step_*.vtp")} |
                     {f.parent for f in out.rglob("step_*.pvtp")})
    for folder in folders:
        files = sorted(folder.glob("step_*.pvtp")) or sorted(
            f for f in folder.glob("step_*.vtp") if re.fullmatch(r"step_\d+\.vtp", f.name))
        if not files:
            continue
        last = files[-1]
        if last.suffix == ".pvtp":
            from gimpx.io import read_particles

            arrays = read_particles(last)
        else:
            arrays = read_vtp(last)
        rel = last.relative_to(out).as_posix()
        strings[f"vtp_last[{folder.relative_to(out).as_posix()}]"] = last.name
        array_stats(arrays, f"vtp[{rel}]", values)


# ------------------------------------------------------------------------------------------
# workers (run inside the subprocess, PYTHONPATH=tree)
# ------------------------------------------------------------------------------------------
def load_demo(name: str, path: Path):
    """As gimpx.cli.load_demo: import the file as a module, its folder on sys.path."""
    import importlib.util

    folder = str(path.parent.resolve())
    if folder not in sys.path:
        sys.path.insert(0, folder)
    module_name = f"gimpx_demo_{name}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def work_demo(tree: Path, name: str) -> dict:
    import inspect

    settings = DEMO_SETTINGS.get(name, {})
    module = load_demo(name, tree / "demos" / f"{name}.py")
    for attr, expr in settings.get("attrs", {}).items():
        setattr(module, attr, eval(expr, vars(module)))  # noqa: S307 - our own settings
    params = inspect.signature(module.main).parameters
    kwargs = {}
    for k, v in settings.get("kwargs", {}).items():
        if k not in params:
            raise RuntimeError(f"demo {name}: main() takes no argument {k!r}")
        kwargs[k] = tuple(v) if isinstance(v, list) else v
    values: dict = {}
    strings: dict = {}
    with tempfile.TemporaryDirectory(prefix=f"fp_{name}_") as tmp:
        out = Path(tmp) / name
        result = module.main(out=out, screenshot=False, **kwargs)
        replace = {str(out): "<out>", str(tree): "<tree>", tmp: "<tmp>"}
        flatten(result if isinstance(result, dict) else {"return": result}, "result", values,
                strings, replace)
        output_values(out, values, strings)
    return {"values": values, "strings": strings}


def _steps(solver, scene, factors=None):
    """Advance through the scene's loading; a ConvergenceError ends the run (recorded)."""
    import gimpx

    failure = None
    for k, lam in enumerate(scene.loading.factors() if factors is None else factors, start=1):
        try:
            solver.advance(float(lam), k)
        except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
            failure = f"step {k}: {str(exc).splitlines()[0]}"
            break
    return failure


def build_run(name: str):
    """The scene of a solver run."""
    import numpy as np

    import gimpx
    from gimpx import problems

    def block(scheme="ugimp", E=1e3, cells=(6, 6), ppc=2, hardening=0.0, finite=False,
              bbar=False, factors=(0.5, 1.0, 1.5, 2.0, 4.0, 8.0), extra=0):
        nu, sigma_y = 0.3, 1.0
        h = 1.0 / cells[0]
        grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0 + extra * h, 1.0],
                                        [cells[0] + extra, cells[1]])
        points = gimpx.MaterialPoints.seed(grid, ppc, 0.0, box=([0.0, 0.0], [1.0, 1.0]))
        delta_y = (1 - nu * nu) * sigma_y / np.sqrt(1 - nu + nu * nu) / E
        effects = [gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "roller"),
                   gimpx.Dirichlet(1, 1.0, "displacement", components=[1], value=-delta_y)]
        if finite:
            effects.append(gimpx.FiniteStrain())
        if bbar:
            effects.append(gimpx.BBar())
        return gimpx.Scene(grid=grid, points=points,
                           material=gimpx.VonMises(E, nu, sigma_y, hardening=hardening),
                           effects=effects, scheme=scheme,
                           loading=gimpx.Loading(factors_=list(factors)), name="block")

    if name == "column2d_ugimp":
        return problems.self_weight_column(2, 40, steps=3)
    if name == "column2d_cpgimp":
        return problems.self_weight_column(2, 20, scheme="cpgimp", steps=3, E=3e4)
    if name == "column2d_mpm":
        return problems.self_weight_column(2, 20, scheme="mpm", steps=3, E=3e4)
    if name == "column3d_ugimp":
        return problems.self_weight_column(3, 6, steps=2)
    if name == "block_vm_ugimp":
        return block()
    if name == "block_vm_hardening_bbar":
        return block(scheme="mpm", hardening=100.0, bbar=True)
    if name == "softbar_gradient":
        return problems.softening_bar(40, gradient=True, steps=12, end_displacement=0.015)
    if name == "softbar_gradient_moving":  # moving points, the weak zone off the grid
        return problems.softening_bar(40, gradient=True, steps=12, end_displacement=0.015,
                                      offset=0.1, move_points=True)
    if name == "softbar_local":
        return problems.softening_bar(41, steps=12, end_displacement=0.011)
    if name == "softbar_gradient_indirect":
        H, w, L = -200.0, 1.0, 10.0
        scene = problems.softening_bar(80, gradient=True, hardening=H, weak_width=w)
        x = scene.points.x0[:, 0]
        ia = int(np.argmin(np.abs(x - (L / 2 - w))))
        ib = int(np.argmin(np.abs(x - (L / 2 + w))))
        scene.effects[1] = gimpx.Traction(0, L, [1.0])
        scene.loading = gimpx.Loading(steps=12, control=gimpx.IndirectControl(
            ids=[ia, ib], signs=[-1.0, 1.0], component=0, total=0.003))
        return scene
    if name == "pointload_indirect_mpm":
        grid = gimpx.BackgroundGrid.box([0.0], [11.0], [22])
        points = gimpx.MaterialPoints.seed(grid, 2, 0.0, box=([0.0], [10.0]))
        material = gimpx.VonMises(1000.0, 0.0, 1.0, hardening=-50.0)
        points.state = material.initial_state(points.count)
        weak = (points.x[:, 0] > 4.5) & (points.x[:, 0] < 5.0)
        points.state["sigma_y0"][weak] = 0.9
        end = int(np.argmax(points.x[:, 0]))
        ia = int(np.argmin(np.abs(points.x[:, 0] - 4.25)))
        ib = int(np.argmin(np.abs(points.x[:, 0] - 5.75)))
        control = gimpx.IndirectControl(ids=[ia, ib], signs=[-1.0, 1.0], component=0,
                                        total=0.004)
        return gimpx.Scene(grid=grid, points=points, material=material,
                           effects=[gimpx.Dirichlet(0, 0.0, "fixed"),
                                    gimpx.PointLoad([1.0], ids=[end])],
                           scheme="mpm", loading=gimpx.Loading(steps=16, control=control))
    if name == "finite_column_cpgimp":
        scene = problems.self_weight_column(2, 20, scheme="cpgimp", E=2.5e4, steps=6)
        scene.effects.append(gimpx.FiniteStrain())
        return scene
    if name == "finite_block_vm":
        return block(E=50.0, finite=True, factors=(0.5, 1.0, 2.0, 4.0, 8.0), extra=3)
    if name == "traction_block":
        grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.25], [4, 5])
        points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.0, 1.0]))
        effects = [gimpx.Dirichlet(1, 0.0, "fixed"),
                   gimpx.Traction(1, 1.0, [50.0, -100.0], within=([0.0, 1.0], [0.5, 1.0]))]
        return gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(1e4, 0.3),
                           effects=effects, scheme="ugimp", loading=gimpx.Loading(steps=3))
    if name == "large_column2d_ugimp":
        return problems.self_weight_column(2, 1000, steps=2)
    if name == "large_column2d_mpm":
        return problems.self_weight_column(2, 600, scheme="mpm", steps=2, E=3e4)
    if name == "large_column3d_ugimp":
        return problems.self_weight_column(3, 300, steps=2)
    if name == "large_block_vm_ugimp":
        return block(cells=(24, 24), factors=(0.5, 1.5, 3.0, 6.0))
    if name == "large_block_vm_bbar_mpm":
        return block(scheme="mpm", cells=(24, 24), hardening=100.0, bbar=True,
                     factors=(0.5, 1.5, 3.0, 6.0))
    if name == "large_softbar_gradient":
        return problems.softening_bar(600, gradient=True, steps=12, end_displacement=0.015)
    if name == "large_finite_column_cpgimp":
        scene = problems.self_weight_column(2, 600, scheme="cpgimp", E=2.5e4, steps=4)
        scene.effects.append(gimpx.FiniteStrain())
        return scene
    if name == "large_finite_block_vm":
        return block(E=50.0, cells=(24, 24), finite=True, factors=(0.5, 1.0, 1.5, 2.0),
                     extra=10)
    raise KeyError(name)


def work_run(tree: Path, name: str) -> dict:
    import numpy as np

    import gimpx

    values: dict = {}
    strings: dict = {}
    scene = build_run(name)
    solver = gimpx.Solver(scene.validate())
    with np.errstate(divide="ignore", invalid="ignore"):
        failure = _steps(solver, scene)
    strings["failure"] = str(failure)
    history_values(solver.history, "history", values)
    try:
        from gimpx.io import point_arrays

        arrays = point_arrays(solver.points)
    except ImportError:
        p = solver.points
        arrays = {"x": p.x, "stress": p.stress, "volume": p.volume}
    arrays = dict(arrays)
    arrays["x"] = solver.points.x
    array_stats(arrays, "points", values)
    return {"values": values, "strings": strings}


def worker(args) -> int:
    tree = Path(args.tree).resolve()
    kind, name = args.worker.split(":", 1)
    t0 = time.perf_counter()
    try:
        data = work_demo(tree, name) if kind == "demo" else work_run(tree, name)
        data["status"] = "ok"
    except Exception as exc:  # recorded: a case that fails is compared as such
        import traceback

        traceback.print_exc()
        data = {"status": "error", "values": {},
                "strings": {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}"}}
    data["inner_wall_time"] = time.perf_counter() - t0
    Path(args.result).write_text(json.dumps(data, indent=0))
    return 0


# ------------------------------------------------------------------------------------------
# driver
# ------------------------------------------------------------------------------------------
def all_cases(tree: Path) -> list[str]:
    demos = sorted(p.stem for p in (tree / "demos").glob("*.py") if not p.name.startswith("_"))
    return [f"demo:{d}" for d in demos] + [f"run:{r}" for r in RUNS]


def select(cases: list[str], only: str | None) -> list[str]:
    if not only:
        return cases
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    chosen = [c for c in cases if c in wanted or c.split(":", 1)[1] in wanted]
    unknown = [w for w in wanted if w not in chosen and not any(
        c.split(":", 1)[1] == w for c in chosen)]
    if unknown:
        sys.exit(f"fingerprint: unknown case(s) {unknown}; known: {', '.join(cases)}")
    return chosen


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


def driver(args) -> int:
    tree = Path(args.tree).resolve()
    out = Path(args.out).resolve()
    cases = select(all_cases(tree), args.only)
    logs = WORK / "logs" / out.stem
    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               NUMBA_CACHE_DIR=str(WORK / "numba_cache" / tree.name), MPLBACKEND="Agg")
    result = {"meta": {"tree": str(tree), "revision": git_rev(tree),
                       "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                       "python": PYTHON, "host": platform.node(),
                       "loadavg_start": os.getloadavg(),
                       "settings": {"demos": DEMO_SETTINGS, "runs": list(RUNS)},
                       "timing": {}},
              "cases": {}}
    total_wall, total_cpu = 0.0, 0.0
    for case in cases:
        res_file = logs / (case.replace(":", "_") + ".result.json")
        res_file.unlink(missing_ok=True)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        with open(logs / (case.replace(":", "_") + ".log"), "w") as log:
            try:
                proc = subprocess.run(
                    [PYTHON, str(Path(__file__).resolve()), "--tree", str(tree), "--worker",
                     case, "--result", str(res_file)],
                    cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT,
                    timeout=args.timeout)
                rc = proc.returncode
            except subprocess.TimeoutExpired:
                rc = "timeout"
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        total_wall += wall
        total_cpu += cpu
        if rc == "timeout":
            data = {"status": "skipped", "values": {},
                    "strings": {"reason": f"timeout after {args.timeout} s"}}
        elif res_file.exists():
            data = json.loads(res_file.read_text())
        else:
            data = {"status": "error", "values": {},
                    "strings": {"error": f"worker exit code {rc}, no result (see log)"}}
        inner = data.pop("inner_wall_time", None)
        result["cases"][case] = data
        result["meta"]["timing"][case] = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                                          "inner_wall_s": None if inner is None
                                          else round(inner, 2)}
        print(f"{case:36s} {data['status']:7s} wall {wall:7.1f} s  cpu {cpu:7.1f} s  "
              f"{len(data['values'])} values", flush=True)
        out.write_text(json.dumps(result, indent=1, allow_nan=True))  # partial results too
    result["meta"]["total_wall_s"] = round(total_wall, 1)
    result["meta"]["total_cpu_s"] = round(total_cpu, 1)
    result["meta"]["loadavg_end"] = os.getloadavg()
    result["meta"]["finished"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    out.write_text(json.dumps(result, indent=1, allow_nan=True))
    print(f"total wall {total_wall:.1f} s, cpu {total_cpu:.1f} s -> {out}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", required=True, help="the gimpx tree (its root)")
    parser.add_argument("--out", help="the fingerprint JSON to write")
    parser.add_argument("--only", help="comma-separated case names (demo:NAME, run:NAME)")
    parser.add_argument("--timeout", type=float, default=900.0,
                        help="seconds per case before it is recorded as skipped")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    if not args.out:
        parser.error("--out is required")
    return driver(args)


if __name__ == "__main__":
    sys.exit(main())
