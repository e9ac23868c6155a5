"""Accuracy against wall time: MPM, uGIMP and cpGIMP on three problems with exact solutions.

* ``column_small``: the elastic self-weight column (:func:`gimpx.problems.self_weight_column`,
  2D, E = 1e6 so rho g l0 / E = 8e-3), one load step; error = volume-weighted mean
  |sigma_yy - sigma_exact| / (rho g l0) (:func:`gimpx.problems.column_error`);
* ``column_large``: the same column with E = 2.5e4 (the base compressed by 22 %) and the
  finite-strain effect, 20 load steps, the same error measure (the Cauchy stress stays exact
  at large strain); the displacement error against the closed form is recorded too;
* ``bar``: the 1D gradient-plasticity softening bar (:func:`gimpx.problems.softening_bar`,
  ``gradient=True``: c = ``GradientPlasticity.from_band_width(1.0, -50).c``, 25 steps);
  error = max over the steps of |sigma - sigma_exact|
  (:func:`gimpx.problems.softening_bar_stress`, with the zone's effective width W).

Over the scheme, the grid spacing and the points per cell (per direction): the error, the
wall time of ``scene.run()`` (best of 3 for runs under 2 s) and its split by solver phase
(``solver.timer.totals``). Observed orders: log(e_h / e_h/2) / log 2 and a least-squares
slope of log e against log h.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from matplotlib.ticker import NullFormatter

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    ROUND_OFF,
    machine_info,
    observed_orders,
    pareto_front,
    parser,
    plt,
    save,
    set_threads,
    warm_up,
)

import gimpx  # noqa: E402
from gimpx import problems  # noqa: E402
from gimpx.gradient import GradientPlasticity  # noqa: E402

NAME = "accuracy_vs_time"
SCHEMES = ("mpm", "ugimp", "cpgimp")
PHASES = ("locate_basis", "material", "assembly", "solve", "output")
FULL = {"column_cells": (10, 20, 40, 80, 160), "ppc": (1, 2, 3, 4),
        "bar_cells": (40, 80, 160, 320, 640), "bar_ppc": (4, 8)}
QUICK = {"column_cells": (10, 20, 40), "ppc": (1, 2),
         "bar_cells": (40, 80, 160), "bar_ppc": (4,)}
LARGE = {"E": 2.5e4, "steps": 20, "height": 10.0, "density": 80.0, "g": 10.0}
BAR = {"band_width": 1.0, "H": -50.0}


def column_scene(cells: int, ppc: int, scheme: str, large: bool) -> gimpx.Scene:
    if not large:
        return problems.self_weight_column(2, cells, points_per_cell=ppc, scheme=scheme,
                                           E=1e6, steps=1)
    scene = problems.self_weight_column(2, cells, points_per_cell=ppc, scheme=scheme,
                                        E=LARGE["E"], steps=LARGE["steps"],
                                        height=LARGE["height"], density=LARGE["density"],
                                        g=LARGE["g"])
    scene.effects.append(gimpx.FiniteStrain())
    return scene


def bar_error(b: dict, solver: gimpx.Solver) -> float:
    """max over the steps of |sigma - sigma_exact| (end reaction against the closed form);
    ``b``: the parameters of :func:`gimpx.problems.softening_bar_problem`."""
    u = np.array([r.load_factor for r in solver.history]) * b["end_displacement"]
    sigma = np.array([-r.reactions["end"][0] for r in solver.history])
    exact = problems.softening_bar_stress(u, b["length"], b["E"], b["sigma_y_weak"], b["H"],
                                          b["w"])
    return float(np.abs(sigma - exact).max())


def run_case(make, error, repeats: int = 3, short: float = 2.0) -> dict:
    """Run a fresh scene from ``make()`` (best of ``repeats`` while a run takes < ``short`` s);
    the error and the phase times of the best run. A failed run is recorded, not raised."""
    best = None
    for k in range(repeats):
        scene = make()
        t0 = time.perf_counter()
        try:
            solver = scene.run()
        except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
            return {"error": None, "failure": f"{type(exc).__name__}: {exc}"[:300],
                    "time": time.perf_counter() - t0}
        wall = time.perf_counter() - t0
        if best is None or wall < best["time"]:
            totals = dict(solver.timer.totals)
            best = {"time": wall, "phases": {p: totals.get(p, 0.0) for p in PHASES},
                    "steps": len(solver.history),
                    "iterations": int(sum(r.iterations for r in solver.history)),
                    "cuts": int(sum(r.cuts for r in solver.history)),
                    "points": scene.points.count, **error(scene, solver)}
            best["phases"]["other"] = wall - sum(best["phases"].values())
        if k == 0 and wall >= short:
            break
    return best


def column_errors(scene, solver) -> dict:
    out = {"error": problems.column_error(scene, LARGE["height"], LARGE["density"], LARGE["g"])}
    if scene.finite_strain:
        try:
            from gimpx.analytical import hencky_column_displacement_error

            out["displacement_error"] = hencky_column_displacement_error(
                scene.points, LARGE["height"], LARGE["E"], LARGE["density"], LARGE["g"])
        except ImportError:  # pragma: no cover
            pass
    return out


def main(argv: list[str] | None = None) -> dict:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    warm_up()
    runs: list[dict] = []
    for problem in ("column_small", "column_large"):
        large = problem == "column_large"
        for scheme in SCHEMES:
            for ppc in sizes["ppc"]:
                for cells in sizes["column_cells"]:
                    r = run_case(lambda c=cells, p=ppc, s=scheme, b=large: column_scene(c, p, s, b),
                                 column_errors, repeats=1 if (large and args.quick) else 3)
                    r.update(problem=problem, scheme=scheme, ppc=ppc, cells=cells,
                             h=10.0 / cells)
                    runs.append(r)
                    _print(r)
    for ppc in sizes["bar_ppc"]:
        for cells in sizes["bar_cells"]:
            reference = problems.softening_bar_problem(
                cells, points_per_cell=ppc, gradient=True, hardening=BAR["H"],
                weak_width=BAR["band_width"]).parameters
            r = run_case(lambda n=cells, p=ppc: problems.softening_bar(
                n, points_per_cell=p, gradient=True, hardening=BAR["H"],
                weak_width=BAR["band_width"]),
                lambda s, sol, b=reference: {"error": bar_error(b, sol)}, repeats=3)
            r.update(problem="bar", scheme="ugimp", ppc=ppc, cells=cells, h=10.0 / cells)
            runs.append(r)
            _print(r)
    orders = _orders(runs)
    for o in orders:
        print(f"order {o['problem']:12s} {o['scheme']:6s} ppc {o['ppc']}: pairwise "
              f"{np.round(o['pairwise'], 2).tolist()}, fit {o['fit']:.2f}")
    fronts = {}
    for problem in ("column_small", "column_large", "bar"):
        sel = [i for i, r in enumerate(runs) if r["problem"] == problem and r["error"]]
        front = pareto_front([runs[i]["time"] for i in sel], [runs[i]["error"] for i in sel])
        fronts[problem] = [sel[i] for i in front]
        print(f"Pareto front {problem}: " + ", ".join(
            f"{runs[i]['scheme']}/{runs[i]['ppc']}ppc/{runs[i]['cells']}c "
            f"({runs[i]['error']:.2e} in {runs[i]['time']:.3f} s)" for i in fronts[problem]))
    _pareto_figure(runs, fronts, args.out / f"{NAME}.png")
    _convergence_figure(runs, args.out / f"{NAME}_convergence.png")
    save(args.out, NAME, machine,
         {**sizes, "column_small": {"E": 1e6, "steps": 1, "nu": 0.0}, "column_large": LARGE,
          "bar": {**BAR, "c": GradientPlasticity.from_band_width(
              BAR["band_width"], BAR["H"]).c, "steps": 25}, "schemes": SCHEMES,
          "timing": "wall time of scene.run(), best of 3 for runs under 2 s"},
         {"runs": runs, "orders": orders, "pareto_front": fronts})
    return {"runs": runs, "orders": orders}


def _print(r: dict) -> None:
    head = f"{r['problem']:12s} {r['scheme']:6s} ppc {r['ppc']} cells {r['cells']:4d}"
    if r["error"] is None:
        print(f"{head}: FAILED {r['failure'][:120]}")
        return
    ph = r["phases"]
    print(f"{head}: N = {r['points']:5d}, error {r['error']:.3e}, {r['time']:.3f} s "
          f"(assembly {ph['assembly']:.3f}, solve {ph['solve']:.3f}, material "
          f"{ph['material']:.3f}, locate {ph['locate_basis']:.3f})")


def _orders(runs: list[dict]) -> list[dict]:
    out = []
    keys = sorted({(r["problem"], r["scheme"], r["ppc"]) for r in runs},
                  key=lambda k: (k[0], SCHEMES.index(k[1]), k[2]))
    for problem, scheme, ppc in keys:
        sel = sorted((r for r in runs if (r["problem"], r["scheme"], r["ppc"])
                      == (problem, scheme, ppc) and r["error"]), key=lambda r: -r["h"])
        if len(sel) < 2:
            continue
        entry = {"problem": problem, "scheme": scheme, "ppc": ppc,
                 "cells": [r["cells"] for r in sel], "errors": [r["error"] for r in sel],
                 **observed_orders([r["h"] for r in sel], [r["error"] for r in sel])}
        if "displacement_error" in sel[0]:
            d = observed_orders([r["h"] for r in sel], [r["displacement_error"] for r in sel])
            entry["displacement_pairwise"], entry["displacement_fit"] = d["pairwise"], d["fit"]
        out.append(entry)
    return out


def _pareto_figure(runs, fronts, path: Path) -> None:
    titles = {"column_small": "elastic column, small strain (1 step)",
              "column_large": "column, finite strain (E = 25 kPa, 20 steps)",
              "bar": "gradient softening bar, uGIMP (25 steps)"}
    markers = {1: "v", 2: "o", 3: "s", 4: "D", 8: "^"}
    colors = {"mpm": "C0", "ugimp": "C1", "cpgimp": "C2"}
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for ax, problem in zip(axes, titles, strict=True):
        sel = [r for r in runs if r["problem"] == problem and r["error"]]
        for r in sel:
            ax.loglog(r["time"], max(r["error"], ROUND_OFF), markers[r["ppc"]],
                      color=colors[r["scheme"]], ms=4 + r["cells"] ** 0.5 / 3, alpha=0.8)
        front = [runs[i] for i in fronts[problem]]
        ax.loglog([r["time"] for r in front], [max(r["error"], ROUND_OFF) for r in front],
                  "k-", lw=1, label="Pareto front")
        if any(r["error"] < ROUND_OFF for r in sel):
            ax.axhline(ROUND_OFF, color="grey", lw=0.6, ls=":",
                       label=f"exact to round-off (drawn at {ROUND_OFF:g})")
        for scheme in SCHEMES:
            if any(r["scheme"] == scheme for r in sel):
                ax.plot([], [], "o", color=colors[scheme], label=scheme)
        for ppc in sorted({r["ppc"] for r in sel}):
            ax.plot([], [], markers[ppc], color="grey", label=f"{ppc} pt/cell/axis")
        ax.set_title(titles[problem], fontsize=10)
        ax.set_xlabel("wall time of the run (s)")
        ax.set_ylabel("error" + (" (max |sigma - exact|)" if problem == "bar"
                                 else " / (rho g l0)"))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("error against time (marker size grows with the number of cells)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _convergence_figure(runs, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    styles = {"mpm": "-", "ugimp": "--", "cpgimp": ":"}
    for ax, problem in zip(axes, ("column_small", "column_large", "bar"), strict=True):
        keys = sorted({(r["scheme"], r["ppc"]) for r in runs if r["problem"] == problem},
                      key=lambda k: (SCHEMES.index(k[0]), k[1]))
        for scheme, ppc in keys:
            sel = sorted((r for r in runs if r["problem"] == problem and r["scheme"] == scheme
                          and r["ppc"] == ppc and r["error"]), key=lambda r: r["h"])
            if sel:
                ax.loglog([r["h"] for r in sel], [max(r["error"], ROUND_OFF) for r in sel],
                          "o" + styles[scheme], ms=3, color=f"C{ppc - 1}",
                          label=f"{scheme} {ppc} pt")
        ax.set_title(problem)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("cell size h")
        ax.set_ylabel("error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
