"""Shared helpers of the gimpx benchmarks: machine record, repeated timings, result files,
scenes of a given size, one measurement per subprocess (peak memory), fitted exponents."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

LOAD_CAVEAT = (
    "Timings were taken on a 2-core machine shared with other work; the 1-minute load average "
    "at the start and end of each run is recorded under machine.load_average. The best of "
    "several repeats is reported for short measurements; expect 10-50 % noise on single runs."
)


# -- command line ------------------------------------------------------------------------------
def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with ``--quick`` (small sizes, < 1 minute) and ``--out``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true",
                   help="small sizes only (well under a minute); default: the full study")
    p.add_argument("--out", type=Path, default=RESULTS,
                   help=f"folder of the JSON and PNG results (default {RESULTS})")
    p.add_argument("--threads", type=int, default=None,
                   help="numba threads of the compiled kernels (default: numba's, one per "
                        "core); also passed to the child processes")
    return p


def keep_freed_memory_or_fail(enable: bool) -> None:
    """With ``enable``, keep freed memory in this process (:func:`gimpx.memory.
    keep_freed_memory`, as ``gimpx run`` does) for a benchmark's ``--keep-freed-memory``;
    raise where the C library is not glibc."""
    if not enable:
        return
    from gimpx.memory import keep_freed_memory

    if not keep_freed_memory():
        raise RuntimeError("--keep-freed-memory needs glibc")


def set_threads(threads: int | None) -> None:
    """Set the numba thread count here and (NUMBA_NUM_THREADS) in child processes."""
    if threads is None:
        return
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    try:
        import numba

        numba.set_num_threads(threads)
    except ImportError:  # pragma: no cover
        pass


# -- the machine -------------------------------------------------------------------------------
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def machine_info() -> dict[str, Any]:
    """Platform, CPU, library versions, date and current load (recorded in every result)."""
    from gimpx._dolfinx import PETSc, dolfinx

    try:
        import numba

        numba_version, threads = numba.__version__, numba.get_num_threads()
    except ImportError:  # pragma: no cover
        numba_version, threads = None, 1
    return {
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba_version,
        "numba_threads": threads,
        "dolfinx": dolfinx.__version__,
        "petsc": ".".join(str(v) for v in PETSc.Sys.getVersion()),
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "load_average": {"start": list(os.getloadavg())},
        "gimpx_revision_start": git_revision(),
    }


def git_revision() -> str | None:
    """The commit of the gimpx checkout (and '+dirty' with local changes), if known."""
    try:
        root = HERE.parent
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "gimpx"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def save(out: Path, name: str, machine: dict, parameters: dict, numbers: dict) -> Path:
    """Write ``out/NAME.json`` with the machine record, the parameters and the numbers."""
    out.mkdir(parents=True, exist_ok=True)
    machine["load_average"]["end"] = list(os.getloadavg())
    data = {"benchmark": name, "machine": machine, "gimpx_revision": git_revision(),
            "caveat": LOAD_CAVEAT, "parameters": parameters, "results": numbers}
    path = out / f"{name}.json"
    path.write_text(json.dumps(_finite(data), indent=1, default=_jsonable))
    print(f"wrote {path}")
    return path


def _finite(x):
    """NaN and infinities as null (strict JSON)."""
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


# -- timing ------------------------------------------------------------------------------------
def best_of(fn: Callable[[], Any], repeats: int = 3, min_total: float = 0.2,
            max_repeats: int = 20) -> tuple[float, list[float], Any]:
    """Run ``fn`` at least ``repeats`` times, and more (up to ``max_repeats``) while the runs
    took less than ``min_total`` seconds together; the best wall time, all times and the last
    result. The best run is the one least disturbed by other work on the machine."""
    times, result = [], None
    while len(times) < max(1, repeats) or (sum(times) < min_total
                                             and len(times) < max_repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), times, result


def best_wall_cpu(fn: Callable[[], Any], repeats: int = 3, min_total: float = 0.2,
                  max_repeats: int = 20) -> tuple[float, float, Any]:
    """Like :func:`best_of`, recording the process CPU time too: (best wall, best CPU, last
    result). CPU time is steadier than wall time on a loaded machine for serial code; for
    multi-threaded code it is the sum over the threads (spin-waiting included)."""
    walls, cpus, result = [], [], None
    while len(walls) < max(1, repeats) or (sum(walls) < min_total
                                             and len(walls) < max_repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), result


def cpu_times(fn: Callable[[], Any], repeats: int) -> dict[str, Any]:
    """Run ``fn`` ``repeats`` times: the best process CPU time (``best``), its spread
    (max / min), every CPU time (``all``), and the wall times (``wall_best``, ``wall_all``).
    Process CPU time is steadier than wall time on a shared machine for serial code."""
    times, walls = [], []
    for _ in range(max(1, repeats)):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        times.append(max(time.process_time() - c0, 1e-9))
        walls.append(time.perf_counter() - t0)
    return {"best": min(times), "spread": max(times) / min(times), "all": times,
            "wall_best": min(walls), "wall_all": walls}


def interleaved_cpu_times(fns: dict[str, Callable[[], Any]], repeats: int
                          ) -> dict[str, dict[str, Any]]:
    """:func:`cpu_times` of several functions, run in turn within each repeat (round r runs
    every function once before round r + 1 starts), so that a slow spell of a shared machine
    falls on all of them alike instead of on one side of a ratio.

    Returns:
        {name: the :func:`cpu_times` record of that function}.
    """
    times: dict[str, list[float]] = {k: [] for k in fns}
    walls: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            times[name].append(max(time.process_time() - c0, 1e-9))
            walls[name].append(time.perf_counter() - t0)
    return {k: {"best": min(times[k]), "spread": max(times[k]) / min(times[k]),
                "all": times[k], "wall_best": min(walls[k]), "wall_all": walls[k]}
            for k in fns}


def dolfinx_elastic_forms(V, lam: float, mu: float, quadrature_degree: int, u_values=None):
    """DOLFINx's compiled linear-elastic forms on the vector space ``V``: the bilinear form
    inner(sigma(u), eps(v)) dx and the residual inner(sigma(u_h), eps(v)) dx of a Function
    u_h (set to ``u_values``, flat, if given), both at ``quadrature_degree``.

    Returns:
        (bilinear form, linear form, u_h).
    """
    import ufl

    from gimpx._dolfinx import dolfinx

    dim = V.mesh.geometry.dim
    dx = ufl.dx(metadata={"quadrature_degree": quadrature_degree})

    def eps(w):
        return ufl.sym(ufl.grad(w))

    def sigma(w):
        return 2.0 * mu * eps(w) + lam * ufl.tr(eps(w)) * ufl.Identity(dim)

    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    uh = dolfinx.fem.Function(V)
    if u_values is not None:
        uh.x.array[:] = u_values
    a_form = dolfinx.fem.form(ufl.inner(sigma(u), eps(v)) * dx)
    L_form = dolfinx.fem.form(ufl.inner(sigma(uh), eps(v)) * dx)
    return a_form, L_form, uh


def repeats_for(seconds: float, short: float = 2.0, repeats: int = 3) -> int:
    """Best of ``repeats`` for measurements shorter than ``short`` seconds, else one."""
    return repeats if seconds < short else 1


def fit_exponent(n, t) -> float:
    """Least-squares slope of log t against log n (t ~ n^p); NaN with fewer than two sizes."""
    n, t = np.asarray(n, float), np.asarray(t, float)
    ok = (n > 0) & (t > 0) & np.isfinite(t)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(n[ok]), np.log(t[ok]), 1)[0])


ROUND_OFF = 1e-12  # errors below this are exact to round-off: no order is computed from them


def observed_orders(h, e, floor: float = ROUND_OFF) -> dict[str, Any]:
    """Orders log(e_i / e_i+1) / log(h_i / h_i+1) between levels and the least-squares slope
    (NaN where an error is below ``floor``, i.e. exact to round-off)."""
    h, e = np.asarray(h, float), np.asarray(e, float)
    pair = [float(np.log(e[i] / e[i + 1]) / np.log(h[i] / h[i + 1]))
            if e[i] > floor and e[i + 1] > floor else float("nan") for i in range(h.size - 1)]
    ok = e > floor
    return {"pairwise": pair, "fit": fit_exponent(h[ok], e[ok]),
            "exact_to_round_off": bool(np.all(~ok))}


def pareto_front(time_s, error) -> list[int]:
    """Indices of the points no other point beats in both time and error (sorted by time)."""
    t, e = np.asarray(time_s, float), np.asarray(error, float)
    order = np.argsort(t, kind="stable")
    front, best = [], np.inf
    for i in order:
        if np.isfinite(e[i]) and e[i] < best:
            front.append(int(i))
            best = e[i]
    return front


# -- scenes ------------------------------------------------------------------------------------
#: height, density and g of block_scene's defaults (with nu = 0 the reference of
#: :func:`gimpx.problems.column_error`; self_weight_column has the same defaults)
BLOCK_COLUMN = {"height": 10.0, "density": 80.0, "g": 10.0}


def block_scene(dim: int, cells: int, points_per_cell: int = 2, scheme: str = "ugimp",
                E: float = 1e6, nu: float = 0.3, size: float = 10.0, density: float = 80.0,
                g: float = 10.0, steps: int = 1, material=None, petsc_options=None,
                finite_strain: bool = False, headroom: int = 0, effects=()):
    """A square (2D) or cube (3D) of ``cells`` cells per axis under gravity, with rollers on
    the sides and the base: ``cells^d * points_per_cell^d`` points filling the grid. With
    nu = 0 it is a wide self-weight column (sigma_yy = -rho g (l0 - Y))."""
    import gimpx

    h = size / cells
    lower = [0.0] * dim
    upper = [size] * (dim - 1) + [size + headroom * h]
    grid = gimpx.BackgroundGrid.box(lower, upper, [cells] * (dim - 1) + [cells + headroom])
    top = [size] * dim
    points = gimpx.MaterialPoints.seed(grid, points_per_cell, density, box=(lower, top))
    fx = [gimpx.Gravity([0.0] * (dim - 1) + [-g])]
    for axis in range(dim - 1):
        fx += [gimpx.Dirichlet(axis, 0.0, "roller"), gimpx.Dirichlet(axis, size, "roller")]
    fx.append(gimpx.Dirichlet(dim - 1, 0.0, "roller"))
    if finite_strain:
        fx.append(gimpx.FiniteStrain())
    fx += list(effects)
    material = gimpx.LinearElastic(E, nu) if material is None else material
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=fx,
                        scheme=scheme, loading=gimpx.Loading(steps=steps),
                        solver=gimpx.SolverSettings(petsc_options=dict(petsc_options or {})),
                        name=f"block_{dim}d")
    return scene


_WARM = False


def warm_up() -> None:
    """Load the compiled (numba) kernels and PETSc/MUMPS once per process, outside every
    timing: elastic steps in 2D/3D (shared tangent) and von Mises steps (per-point tangent),
    large enough (over 2000 points) to take the compiled path and not the numpy one of tiny
    scenes, and a gradient-plasticity bar."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    import gimpx

    for dim, cells in ((2, 24), (3, 8)):
        for scheme in ("ugimp", "mpm"):
            block_scene(dim, cells, scheme=scheme).run()
        block_scene(dim, cells, material=gimpx.VonMises(1e6, 0.3, 1e9)).run()
    from gimpx.problems import softening_bar

    softening_bar(8, steps=2).run()


# -- one measurement per process ----------------------------------------------------------------
def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (getrusage ru_maxrss, KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_child(script: Path, spec: dict, timeout: float = 3600.0) -> dict:
    """Run ``script --child JSON`` in a fresh Python and return the JSON it prints last
    (so each size is measured alone, its peak memory included). A failure is returned as
    {"error": ...} rather than raised."""
    cmd = [sys.executable, str(script), "--child", json.dumps(spec)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s", "spec": spec}
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail), "spec": spec}
    out = json.loads(lines[-1])
    out["process_wall_time"] = wall
    return out


def run_measurement(script: Path, measure: Callable[[dict], dict], spec: dict,
                    in_process: bool, timeout: float = 3600.0) -> dict:
    """``measure(spec)`` in this process (quick mode: no start-up cost, but the peak memory
    is this process's so far) or alone in a child process (:func:`run_child`)."""
    if not in_process:
        return run_child(script, spec, timeout)
    try:
        out = measure(spec)
    except Exception as exc:  # noqa: BLE001 - a failed size is reported, not fatal
        return {"error": f"{type(exc).__name__}: {exc}", "spec": spec}
    out["peak_rss_mib"] = peak_rss_mib()
    out["peak_rss_note"] = "measured in-process (quick mode): peak of the whole run so far"
    return out


def child_main(argv: list[str], measure: Callable[[dict], dict]) -> bool:
    """If ``argv`` holds ``--child JSON``, run ``measure(spec)``, print its JSON (with the
    peak memory) and return True."""
    if "--child" not in argv:
        return False
    spec = json.loads(argv[argv.index("--child") + 1])
    result = measure(spec)
    result["peak_rss_mib"] = peak_rss_mib()
    print(json.dumps(result, default=_jsonable))
    return True


__all__ = [
    "LOAD_CAVEAT", "RESULTS", "ROUND_OFF", "best_of", "best_wall_cpu", "block_scene",
    "child_main", "cpu_times", "dolfinx_elastic_forms", "fit_exponent", "machine_info",
    "observed_orders", "pareto_front", "parser", "peak_rss_mib", "plt",
    "repeats_for", "run_child", "run_measurement", "save", "set_threads", "warm_up",
]
