"""What each piece of physics costs: gradient against local plasticity, finite against small
strain, and the price of listing effects a scene does not need.

1. The 1D softening bar (:func:`gimpx.problems.softening_bar`, 25 steps): the gradient model
   on the coarsest grid of a refinement list whose max |sigma - sigma_exact| over the steps
   is within 2 % of the peak stress (sigma_y_weak = 0.9); the local model (no gradient term)
   on the same grid and on each coarser one, stepped to the end or to its first failed step.
   The local model has no length scale: its weak zone may soften uniformly (which is the
   closed form's load path too) or localise into a narrower band and snap back, which
   displacement control cannot follow; which one happens depends on the grid and on
   round-off; a 0.1 % weaker cell next to the centre (as in demos/softening_bar.py) makes it
   localise into that cell. Costs are compared per converged step.
2. The soft self-weight column (E = 25 kPa, 20 steps) at small strain and with the
   finite-strain effect: the one-cell column of :func:`gimpx.problems.self_weight_column`
   and a wide block (nu = 0, the same 1D solution) with many more points.
3. An elastic block (one step) solved with LinearElastic, with a VonMises material whose
   yield stress is never reached, and with that VonMises plus a gradient_plasticity effect
   that never activates: the phase times show what the plasticity code path costs when it
   does nothing.

Wall times are best of 3 for runs under 2 s.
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
    machine_info,
    parser,
    plt,
    save,
    set_threads,
    warm_up,
)

import gimpx  # noqa: E402
from gimpx import problems  # noqa: E402
from gimpx.gradient import GradientPlasticity  # noqa: E402

NAME = "physics_cost"
PHASES = ("locate_basis", "material", "assembly", "solve", "output")
H, WIDTH, PEAK = -50.0, 1.0, 0.9
ACCURACY = 0.02
PERTURBATION = 1e-3  # relative weakening of one cell next to the centre of the bar
FULL = {"bar_cells": (80, 160, 320, 480, 640, 960), "column_cells": 40, "block_cells": 128,
        "block_steps": 5, "effects_cells": 128}
QUICK = {"bar_cells": (80, 160, 320), "column_cells": 20, "block_cells": 24,
         "block_steps": 3, "effects_cells": 40}


def _phases(solver) -> dict:
    t = dict(solver.timer.totals)
    return {p: t.get(p, 0.0) for p in PHASES}


def timed(make, repeats: int = 3, short: float = 2.0) -> dict:
    """Run ``make()``'s scene to the end (best of ``repeats`` while under ``short`` s)."""
    best = None
    for k in range(repeats):
        scene = make()
        t0 = time.perf_counter()
        solver = scene.run()
        wall = time.perf_counter() - t0
        if best is None or wall < best["time"]:
            steps = len(solver.history)
            best = {"time": wall, "steps": steps, "time_per_step": wall / steps,
                    "phases": _phases(solver), "points": scene.points.count,
                    "newton_iterations": [r.iterations for r in solver.history],
                    "phases_per_step": {p: v / steps for p, v in _phases(solver).items()},
                    "scene": scene}
        if k == 0 and wall >= short:
            break
    return best


def step_bar(cells: int, gradient: bool, perturbed: bool = False) -> dict:
    """Step the bar until the end or the first failed step (after the solver's cuts); with
    ``perturbed`` the cell [L/2, L/2 + h] is made PERTURBATION weaker (as in
    demos/softening_bar.py), which breaks the symmetry of the weak zone. ``gradient``: with
    the gradient effect whose 1D zone is the weak zone (WIDTH)."""
    problem = problems.softening_bar_problem(cells, gradient=gradient, hardening=H,
                                             weak_width=WIDTH)
    scene, b = problem.scene, problem.parameters
    if perturbed:
        length = b["length"]
        x = scene.points.x[:, 0]
        cell = (x > 0.5 * length) & (x < 0.5 * length + length / cells)
        scene.points.state["sigma_y0"][cell] *= 1.0 - PERTURBATION
    scene.validate()
    solver = gimpx.Solver(scene)
    u, sigma, step_times, failure = [], [], [], None
    converged_phases = _phases(solver)
    t_start = time.perf_counter()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        t0 = time.perf_counter()
        try:
            record = solver.advance(float(lam), k)
        except gimpx.ConvergenceError as exc:
            failure = {"step": k, "u": float(lam * b["end_displacement"]),
                       "time": time.perf_counter() - t0, "reason": str(exc)[:200]}
            break
        step_times.append(time.perf_counter() - t0)
        converged_phases = _phases(solver)
        u.append(float(lam * b["end_displacement"]))
        sigma.append(float(-record.reactions["end"][0]))
    total = time.perf_counter() - t_start
    exact = problems.softening_bar_stress(np.array(u), b["length"], b["E"], b["sigma_y_weak"],
                                          b["H"], b["w"])
    return {"cells": cells, "points": scene.points.count, "total_time": total,
            "steps_converged": len(u), "failure": failure,
            "time_per_converged_step": float(np.mean(step_times)) if step_times else None,
            "median_step_time": float(np.median(step_times)) if step_times else None,
            "iterations": [r.iterations for r in solver.history],
            "cuts": [r.cuts for r in solver.history],
            "max_error": float(np.abs(np.array(sigma) - exact).max()) if u else None,
            "phases": _phases(solver), "phases_converged_steps": converged_phases,
            "phases_per_step": {p: v / max(len(u), 1) for p, v in converged_phases.items()},
            "u": u, "sigma": sigma}


def bar_study(cells_list) -> dict:
    c = GradientPlasticity.from_band_width(WIDTH, H).c
    gradient = []
    chosen = None
    for cells in cells_list:
        runs = [step_bar(cells, True) for _ in range(3)]
        r = min(runs, key=lambda x: x["total_time"])
        r["relative_error"] = r["max_error"] / PEAK if r["max_error"] is not None else None
        gradient.append(r)
        print(f"gradient bar {cells:4d} cells: max error {r['max_error']:.4f} "
              f"({100 * r['relative_error']:.2f} % of the peak), {r['total_time']:.2f} s, "
              f"{1e3 * r['time_per_converged_step']:.1f} ms/step")
        if r["failure"] is None and r["relative_error"] <= ACCURACY:
            chosen = r
            break
    if chosen is None:
        chosen = gradient[-1]
        print(f"gradient bar: {ACCURACY:.0%} not reached up to {chosen['cells']} cells; the "
              "finest grid is compared")
    def best(cells, gradient, perturbed=False):
        runs = [step_bar(cells, gradient, perturbed) for _ in range(3)]
        return min(runs, key=lambda x: x["total_time"])

    local = best(chosen["cells"], False)
    local_perturbed = best(chosen["cells"], False, True)
    gradient_perturbed = best(chosen["cells"], True, True)
    # the local model on every grid of the list, with and without the perturbation: where it
    # fails, and whether it followed the uniformly softening branch (the closed form)
    local_refinement = []
    for cells in cells_list:
        for perturbed in (False, True):
            if cells == chosen["cells"]:
                r = local_perturbed if perturbed else local
            else:
                r = step_bar(cells, False, perturbed)
            local_refinement.append({"perturbed": perturbed, **{k: r[k] for k in (
                "cells", "steps_converged", "failure", "max_error", "time_per_converged_step")}})
            f = r["failure"]
            print(f"local bar {cells:4d} cells{' perturbed' if perturbed else '':10s}: "
                  f"{r['steps_converged']} steps" + (f", fails at step {f['step']}" if f else "")
                  + (f", max error {r['max_error']:.2e}" if r["max_error"] is not None else ""))
        if cells == chosen["cells"]:
            break
    for name, r in (("local", local), ("local, perturbed", local_perturbed),
                    ("gradient, perturbed", gradient_perturbed)):
        fail = r["failure"]
        print(f"{name} bar {r['cells']} cells: {r['steps_converged']} steps converged"
              + (f", fails at step {fail['step']} (that step: {fail['time']:.2f} s with cuts)"
                 if fail else f", max error {r['max_error']:.2e}")
              + f", {1e3 * r['time_per_converged_step']:.1f} ms per converged step against "
              f"{1e3 * chosen['time_per_converged_step']:.1f} ms (gradient)")
    return {"c": c, "accuracy": ACCURACY, "peak_stress": PEAK,
            "reached": chosen["relative_error"] <= ACCURACY, "cells": chosen["cells"],
            "perturbation": PERTURBATION,
            "gradient_refinement": gradient, "gradient": chosen, "local": local,
            "local_perturbed": local_perturbed, "gradient_perturbed": gradient_perturbed,
            "local_refinement": local_refinement,
            "ratio_per_step_gradient_over_local":
                chosen["time_per_converged_step"] / local["time_per_converged_step"]}


def column_study(column_cells: int, block_cells: int, block_steps: int) -> dict:
    out = {}
    E = 2.5e4

    def column(finite: bool):
        scene = problems.self_weight_column(2, column_cells, E=E, steps=20)
        if finite:
            scene.effects.append(gimpx.FiniteStrain())
        return scene

    def block(finite: bool):
        return block_scene(2, block_cells, E=E, nu=0.0, steps=block_steps, headroom=1,
                           finite_strain=finite)

    for name, make in (("column", column), ("block", block)):
        entry = {}
        for finite in (False, True):
            r = timed(lambda f=finite, m=make: m(f))
            r["stress_error"] = problems.column_error(r.pop("scene"), **BLOCK_COLUMN)
            entry["finite" if finite else "small"] = r
        entry["ratio_per_step"] = (entry["finite"]["time_per_step"]
                                   / entry["small"]["time_per_step"])
        out[name] = entry
        s, f = entry["small"], entry["finite"]
        print(f"{name} ({s['points']} points): small strain {1e3 * s['time_per_step']:.1f} "
              f"ms/step, finite strain {1e3 * f['time_per_step']:.1f} ms/step "
              f"({entry['ratio_per_step']:.2f}x); material "
              f"{1e3 * s['phases_per_step']['material']:.1f} -> "
              f"{1e3 * f['phases_per_step']['material']:.1f} ms/step")
    return out


def effects_study(cells: int) -> dict:
    E, nu = 1e6, 0.3
    c = GradientPlasticity.from_band_width(WIDTH, H).c
    # 3 x 3 points per cell in all three: what the gradient effect needs (GradientPlasticity.check)
    variants = {
        "elastic": lambda: block_scene(2, cells, points_per_cell=3, E=E, nu=nu),
        "von_mises_never_yields": lambda: block_scene(
            2, cells, points_per_cell=3, material=gimpx.VonMises(E, nu, sigma_y=1e12)),
        "von_mises_gradient_never_yields": lambda: block_scene(
            2, cells, points_per_cell=3, material=gimpx.VonMises(E, nu, sigma_y=1e12,
                                                                 hardening=H),
            effects=[GradientPlasticity(c)]),
    }
    out = {}
    for name, make in variants.items():
        r = timed(make, short=float("inf"))  # best of 3 always: the differences matter
        r.pop("scene")
        out[name] = r
        ph = r["phases"]
        print(f"{name:32s} ({r['points']} points): {r['time']:.3f} s (material "
              f"{ph['material']:.3f}, assembly {ph['assembly']:.3f}, solve {ph['solve']:.3f}, "
              f"locate {ph['locate_basis']:.3f}), Newton {r['newton_iterations']}")
    base = out["elastic"]["time"]
    out["ratios"] = {k: out[k]["time"] / base for k in variants}
    return out


def main(argv: list[str] | None = None) -> dict:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    warm_up()
    results = {"bar": bar_study(sizes["bar_cells"]),
               "strain": column_study(sizes["column_cells"], sizes["block_cells"],
                                      sizes["block_steps"]),
               "effects": effects_study(sizes["effects_cells"])}
    _figure(results, args.out / f"{NAME}.png")
    save(args.out, NAME, machine, {**sizes, "H": H, "band_width": WIDTH,
                                   "accuracy": ACCURACY, "peak_stress": PEAK}, results)
    return results


def _stack(ax, labels, entries, per_step: bool) -> None:
    bottom = np.zeros(len(entries))
    key = "phases_per_step" if per_step else "phases"
    for i, p in enumerate(PHASES[:-1]):
        v = np.array([e[key][p] for e in entries])
        ax.bar(labels, v, bottom=bottom, color=f"C{i}", label=p)
        bottom += v
    ax.tick_params(axis="x", labelsize=7)
    ax.legend(fontsize=7)


def _figure(results: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    bar = results["bar"]
    entries = [bar["gradient"], bar["gradient_perturbed"], bar["local"], bar["local_perturbed"]]
    labels = []
    for name, e in zip(("gradient", "gradient\nperturbed", "local", "local\nperturbed"), entries,
                       strict=True):
        fail = e["failure"]
        labels.append(f"{name}\n{e['steps_converged']} steps"
                      + (f", fails at {fail['step']}" if fail else ""))
    _stack(axes[0], labels, entries, True)
    axes[0].set_title(f"softening bar, {bar['cells']} cells: time per step by phase",
                      fontsize=10)
    axes[0].set_ylabel("s per load step")
    s = results["strain"]
    width = 0.2
    x = np.arange(len(PHASES))  # the phases without output, then the whole step
    for k, (name, kind) in enumerate((("column", "small"), ("column", "finite"),
                                      ("block", "small"), ("block", "finite"))):
        e = s[name][kind]
        v = [e["phases_per_step"][p] for p in PHASES[:-1]] + [e["time_per_step"]]
        axes[1].bar(x + (k - 1.5) * width, v, width, color=f"C{k}",
                    label=f"{name}, {kind} strain ({e['points']} points)")
    axes[1].set_xticks(x, [*PHASES[:-1], "whole step"], fontsize=8)
    axes[1].set_yscale("log")
    axes[1].legend(fontsize=7)
    axes[1].set_title("small against finite strain (time per load step)", fontsize=10)
    axes[1].set_ylabel("s per load step")
    e = results["effects"]
    names = ["elastic", "von_mises_never_yields", "von_mises_gradient_never_yields"]
    _stack(axes[2], ["linear elastic", "von Mises\n(never yields)",
                     "von Mises + gradient\n(never yields)"], [e[n] for n in names], False)
    axes[2].set_title(f"one elastic step, {e['elastic']['points']} points", fontsize=10)
    axes[2].set_ylabel("s")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
