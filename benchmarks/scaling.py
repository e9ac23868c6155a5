"""Scaling of one elastic load step with the number of particles, 2D and 3D, LU and CG+GAMG.

The scene is a square (2D) or cube (3D) of uGIMP particles (2 per cell and axis, E = 1e6,
nu = 0.3) under gravity with rollers on the sides and the base (``_common.block_scene``):
laterally confined, so sigma_yy = -rho g (l0 - Y) for any nu (its error is recorded as a
check). Each size runs alone in a fresh process: the wall time of the load step by solver
phase, the set-up (validate + Solver) beside it, and the peak resident memory of the process
(``getrusage`` ru_maxrss). Linear solvers: MUMPS LU (gimpx's default) and CG + GAMG
(``ksp_rtol`` 1e-10). Growth exponents are least-squares slopes of log t against log N.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    BLOCK_COLUMN,
    block_scene,
    child_main,
    fit_exponent,
    machine_info,
    parser,
    plt,
    run_measurement,
    save,
    set_threads,
    warm_up,
)

NAME = "scaling"
PHASES = ("locate_basis", "material", "assembly", "solve")
SOLVERS = {
    "lu": {},  # gimpx's default: preonly + LU (MUMPS)
    "gamg": {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-10},
}
PPC = 2
FULL = {2: (16, 32, 64, 128, 256, 500), 3: (5, 10, 16, 23, 29, 34)}
QUICK = {2: (16, 32, 64), 3: (5, 8, 10)}
TARGETS = {"2d_1e6_step_s": 60.0, "2d_1e6_peak_gib": 4.0, "3d_1e5_step_s": 60.0}
SKIP_AFTER_S = 100.0  # larger sizes of a (dim, solver) series are skipped after a slower step
FIT_FROM = 1e4  # exponents are fitted over N >= FIT_FROM (below, fixed costs dominate)


def measure(spec: dict) -> dict:
    """One load step of one size (run in a child process)."""
    import gimpx
    from gimpx.problems import column_error

    warm_up()
    dim, cells = spec["dim"], spec["cells"]
    scene = block_scene(dim, cells, points_per_cell=PPC, scheme=spec["scheme"],
                        petsc_options=SOLVERS[spec["solver"]])
    t0 = time.perf_counter()
    scene.validate()
    solver = gimpx.Solver(scene)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    record = solver.advance(1.0, 1)
    step = time.perf_counter() - t0
    totals = dict(solver.timer.totals)
    ksp = getattr(solver, "_ksp", None)
    return {"dim": dim, "cells": cells, "points": scene.points.count,
            "dofs": int(scene.grid.space.dofmap.index_map.size_global * dim),
            "scheme": spec["scheme"], "solver": spec["solver"], "setup": setup, "step": step,
            "phases": {p: totals.get(p, 0.0) for p in PHASES},
            "newton_iterations": record.iterations,
            "ksp_iterations_last": None if ksp is None else int(ksp.getIterationNumber()),
            "stress_error": float(column_error(scene, **BLOCK_COLUMN))}


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if child_main(argv, measure):
        return {}
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--scheme", default="ugimp")
    p.add_argument("--timeout", type=float, default=1200.0,
                   help="seconds allowed for one size (default 1200)")
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    rows = []
    for dim in (2, 3):
        for solver in SOLVERS:
            slow = None
            for cells in sizes[dim]:
                n = (cells * PPC) ** dim
                if slow is not None:
                    rows.append({"dim": dim, "cells": cells, "points": n, "solver": solver,
                                 "skipped": f"the previous size took {slow:.0f} s"})
                    print(f"{dim}D {solver:4s} N = {n:8d}: skipped")
                    continue
                spec = {"dim": dim, "cells": cells, "scheme": args.scheme, "solver": solver}
                r = run_measurement(Path(__file__), measure, spec, in_process=args.quick,
                                    timeout=args.timeout)
                r.setdefault("dim", dim)
                r.setdefault("cells", cells)
                r.setdefault("points", n)
                r.setdefault("solver", solver)
                rows.append(r)
                if "error" in r:
                    print(f"{dim}D {solver:4s} N = {n:8d}: FAILED {r['error'][:200]}")
                    slow = float("inf")
                    continue
                ph = r["phases"]
                print(f"{dim}D {solver:4s} N = {r['points']:8d} ({r['dofs']} dofs): step "
                      f"{r['step']:7.2f} s (assembly {ph['assembly']:.2f}, solve "
                      f"{ph['solve']:.2f}, material {ph['material']:.2f}, locate "
                      f"{ph['locate_basis']:.2f}), setup {r['setup']:.2f} s, peak "
                      f"{r['peak_rss_mib']:.0f} MiB, Newton {r['newton_iterations']}, "
                      f"KSP {r['ksp_iterations_last']}")
                if r["step"] > SKIP_AFTER_S:
                    slow = r["step"]
    analysis = _analyse(rows)
    for line in analysis["lines"]:
        print(line)
    _figure(rows, args.out / f"{NAME}.png")
    save(args.out, NAME, machine,
         {"scheme": args.scheme, "points_per_cell": PPC, "sizes": {str(k): v for k, v in
                                                                  sizes.items()},
          "solvers": SOLVERS, "targets": TARGETS, "E": 1e6, "nu": 0.3,
          "fit_from_points": FIT_FROM, "skip_after_s": SKIP_AFTER_S},
         {"rows": rows, **analysis})
    return {"rows": rows, **analysis}


def _ok(rows, dim, solver):
    return sorted((r for r in rows if r["dim"] == dim and r["solver"] == solver
                   and "step" in r), key=lambda r: r["points"])


def _analyse(rows: list[dict]) -> dict:
    lines, exponents, crossover, targets = [], {}, {}, {}
    for dim in (2, 3):
        for solver in SOLVERS:
            ok = [r for r in _ok(rows, dim, solver) if r["points"] >= FIT_FROM]
            if len(ok) < 2:
                ok = _ok(rows, dim, solver)
            n = [r["points"] for r in ok]
            e = {p: fit_exponent(n, [r["phases"][p] for r in ok]) for p in PHASES}
            e["step"] = fit_exponent(n, [r["step"] for r in ok])
            e["peak_rss"] = fit_exponent(n, [r["peak_rss_mib"] for r in ok])
            e["fitted_over_points"] = n
            exponents[f"{dim}d_{solver}"] = e
            lines.append(f"{dim}D {solver:4s} exponents (N >= {min(n) if n else 0}): " + ", ".join(
                f"{k} {v:.2f}" for k, v in e.items() if k != "fitted_over_points"))
        lu = {r["points"]: r["step"] for r in _ok(rows, dim, "lu")}
        mg = {r["points"]: r["step"] for r in _ok(rows, dim, "gamg")}
        common = sorted(set(lu) & set(mg))
        faster = [n for n in common if mg[n] < lu[n]]
        entry = {"points": common, "lu_step": [lu[n] for n in common],
                 "gamg_step": [mg[n] for n in common],
                 "gamg_faster_from": None, "estimate": None}
        for a, b in zip(common[:-1], common[1:], strict=False):
            ra, rb = np.log(mg[a] / lu[a]), np.log(mg[b] / lu[b])
            if ra > 0 >= rb:  # interpolate the crossing in log N
                t = ra / (ra - rb)
                entry["estimate"] = float(np.exp(np.log(a) + t * (np.log(b) - np.log(a))))
        # the smallest size from which CG + GAMG is faster at every larger size run
        for n in faster:
            if all(m in faster for m in common if m >= n):
                entry["gamg_faster_from"] = n
                break
        crossover[f"{dim}d"] = entry
        lines.append(f"{dim}D LU vs CG+GAMG: " + ", ".join(
            f"N={n}: {lu[n]:.2f}/{mg[n]:.2f} s" for n in common)
            + (f"; crossover near N = {entry['estimate']:.3g}" if entry["estimate"] else "")
            + (f"; CG+GAMG faster from N = {entry['gamg_faster_from']}"
               if entry["gamg_faster_from"] else "; LU faster at every size run"))
    for key, dim, n_target in (("2d", 2, 1e6), ("3d", 3, 1e5)):
        best = None
        for solver in SOLVERS:
            ok = _ok(rows, dim, solver)
            near = [r for r in ok if r["points"] >= 0.9 * n_target]
            if near:
                r = near[0]
                if best is None or r["step"] < best["step"]:
                    best = r
        if best is None:
            targets[key] = {"measured": False, "note": f"no run reached N = {n_target:g}"}
            lines.append(f"target {key}: not measured (no run with N >= {n_target:g})")
            continue
        t_ok = best["step"] < TARGETS[f"{key}_{'1e6' if dim == 2 else '1e5'}_step_s"]
        entry = {"measured": True, "points": best["points"], "solver": best["solver"],
                 "step_s": best["step"], "step_met": t_ok,
                 "peak_gib": best["peak_rss_mib"] / 1024.0, "phases": best["phases"]}
        if dim == 2:
            entry["peak_met"] = entry["peak_gib"] < TARGETS["2d_1e6_peak_gib"]
        targets[key] = entry
        lines.append(f"target {key}: N = {best['points']} step {best['step']:.1f} s with "
                     f"{best['solver']} ({'met' if t_ok else 'NOT met'}), peak "
                     f"{entry['peak_gib']:.2f} GiB")
    return {"exponents": exponents, "crossover": crossover, "targets": targets,
            "lines": lines}


def _figure(rows: list[dict], path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    colors = {"assembly": "C0", "solve": "C3", "material": "C2", "locate_basis": "C4",
              "step": "k"}
    for ax, dim in zip(axes[:2], (2, 3), strict=True):
        for solver, ls in (("lu", "-"), ("gamg", "--")):
            ok = _ok(rows, dim, solver)
            if not ok:
                continue
            n = [r["points"] for r in ok]
            ax.loglog(n, [r["step"] for r in ok], "o" + ls, color="k", ms=4,
                      label=f"load step ({solver})")
            ax.loglog(n, [r["phases"]["solve"] for r in ok], "s" + ls, color=colors["solve"],
                      ms=3, label=f"solve ({solver})")
            if solver == "lu":
                for p in ("assembly", "material", "locate_basis"):
                    ax.loglog(n, [r["phases"][p] for r in ok], "^-", color=colors[p], ms=3,
                              label=p)
        n_target = 1e6 if dim == 2 else 1e5
        ax.plot([n_target], [60.0], "r*", ms=12, label="target: < 60 s")
        ax.set_title(f"{dim}D uGIMP elastic block, one load step")
        ax.set_xlabel("particles N")
        ax.set_ylabel("wall time (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[2]
    for dim, marker in ((2, "o"), (3, "s")):
        for solver, ls in (("lu", "-"), ("gamg", "--")):
            ok = _ok(rows, dim, solver)
            if ok:
                ax.loglog([r["points"] for r in ok], [r["peak_rss_mib"] / 1024 for r in ok],
                          marker + ls, ms=4, label=f"{dim}D {solver}")
    ax.plot([1e6], [4.0], "r*", ms=12, label="2D target: < 4 GiB at 1e6")
    ax.set_title("peak resident memory of the process")
    ax.set_xlabel("particles N")
    ax.set_ylabel("GiB")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
