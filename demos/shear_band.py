# %% [markdown]
# # A shear band in plane-strain compression: gradient against local plasticity
#
# A von Mises block W x H = 1 x 2 (E = 1000, nu = 0.3, sigma_y = 1, linear softening
# H = -50) is compressed between smooth platens: rollers on x = 0 (a symmetry plane) and on
# y = 0 (a smooth base), and a prescribed vertical displacement of the top y = 2 with the
# horizontal one free (a smooth platen). The grid matches the block, 3 x 3 points per cell
# (the C1 multiplier needs at least 3 per direction), small strain (``move_points=False``).
# An imperfection, the square x, y < 0.1 at the corner (the centre of a 2 x 4 specimen
# by symmetry), yields at 0.9: the band starts there.
#
# The loading: one elastic step to a top displacement of 1.8e-3, then steps of 1.2e-3 / 10 up
# to 3.6e-3 (the peak load is reached at about 2.0e-3). Going further, the yield stress of the
# band's core would reach its floor (sigma_y0 + H kappa = 0 at kappa = 0.02), which changes
# the problem.
#
# **Gradient model**: ``GradientPlasticity.from_band_width(0.3, -50)``, i.e.
# c = -H (w / 2 pi)^2 with w = 2 pi l = 0.3, the width of the 1D softening zone. Across a
# fully developed band the stress is nearly uniform, so the 1D argument applies along the
# normal: kappa ~ A (1 + cos(2 pi d / w)) for |d| < w / 2, d the distance from the centre line.
#
# **What is measured** (:func:`band_geometry`): on each row of points y = const in
# 0.3 <= y <= 0.75 (away from the imperfection and from the free edge x = 1) the profile of
# the equivalent plastic strain kappa(x); its peak is the centre of the band on that row and a
# straight line through the centres gives the angle theta from the x axis. Band width, normal
# to the band: ``width_half`` = 2 x (full width at half maximum) x sin(theta), which is exactly
# w for the cosine profile (its FWHM is w/2), and ``width_support`` = (extent of
# kappa > 1e-3 peak plus one point spacing) x sin(theta), the full plastic width. The same is
# measured on the kappa increment of the last step (the active band).

# %%
"""Plane-strain shear band from an imperfection: band angle, band width under refinement,
load-displacement, gradient against local plasticity."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx.gradient import GradientPlasticity  # noqa: E402
from gimpx.problems import (  # noqa: E402
    SHEAR_BAND_DISPLACEMENTS,
    SHEAR_BAND_GRIDS,
    SHEAR_BAND_H,
    SHEAR_BAND_IMPERFECTION,
    SHEAR_BAND_POINTS_PER_CELL,
    SHEAR_BAND_ROWS,
    SHEAR_BAND_TOP,
    SHEAR_BAND_WIDTH,
    band_geometry,
    gathered,
    gathered_values,
    is_root,
    normal_profile,
    prepare,
    provenance,
    rank_sum,
    save_results,
    shear_band_block,
    write_result,
)
from gimpx.solver import Solver, convergence_rate  # noqa: E402

GRIDS = SHEAR_BAND_GRIDS  # cells across the width (the height has twice as many)
BAND_WIDTH = SHEAR_BAND_WIDTH  # w = 2 pi l of the gradient model
H = SHEAR_BAND_H
IMPERFECTION = SHEAR_BAND_IMPERFECTION  # side of the weak square at the corner
POINTS_PER_CELL = SHEAR_BAND_POINTS_PER_CELL
DISPLACEMENTS = SHEAR_BAND_DISPLACEMENTS  # elastic to 1.8e-3, then 15 steps of 1.2e-4
ROWS = SHEAR_BAND_ROWS  # the rows of points where the band is measured
TOP = SHEAR_BAND_TOP  # the name of the platen condition: its reaction is reported under it

# The scene (:func:`gimpx.problems.shear_band_block`) and the band measurement
# (:func:`gimpx.problems.band_geometry`, :func:`gimpx.problems.normal_profile`) are in
# gimpx.problems, where the tests use them too.


# %% [markdown]
# ## Running step by step
#
# Per step: the top displacement, the platen force (the vertical reaction of the top, per
# unit thickness; W = 1 so it is also the mean stress), Newton iterations, cuts, the observed
# Newton order of the last iterations (:func:`gimpx.solver.convergence_rate`) and kappa. A
# step that fails ends the run; what converged is kept.

# %%
def run(scene: gimpx.Scene) -> dict:
    scene.validate()
    solver = Solver(scene)
    total = float(max(DISPLACEMENTS))
    rows: dict[str, list] = {k: [] for k in ("u", "force", "iterations", "cuts", "rate",
                                             "step_time", "plastic_points")}
    comm = scene.grid.comm
    kappa_before = solver.points.state["eq_plastic_strain"].copy()
    previous, previous_ids = kappa_before, solver.points.ids.copy()
    failure = None
    t0 = time.perf_counter()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        previous = solver.points.state["eq_plastic_strain"].copy()
        previous_ids = solver.points.ids.copy()
        try:
            record = solver.advance(float(lam), k)
        except gimpx.ConvergenceError as exc:
            failure = {"step": k, "u": float(lam * total), "reason": str(exc)}
            break
        plastic_points = int(rank_sum(comm, np.count_nonzero(
            solver.points.state["eq_plastic_strain"])))  # over all the ranks
        try:
            rate = convergence_rate(record.residuals) if plastic_points else None
        except ValueError:
            rate = None
        rows["u"].append(float(lam * total))
        rows["force"].append(float(-record.reactions[TOP][1]))
        rows["iterations"].append(record.iterations)
        rows["cuts"].append(record.cuts)
        rows["rate"].append(rate)
        rows["step_time"].append(record.wall_time)
        rows["plastic_points"].append(plastic_points)
    p = gathered(solver)  # all the points on rank 0, None on the others
    previous = gathered_values(comm, previous_ids, previous)  # in the order of p
    if p is None:  # the other ranks: the load-displacement rows only
        return {"rows": rows, "failure": failure, "time": time.perf_counter() - t0}
    kappa = p.state["eq_plastic_strain"].copy()
    return {"rows": rows, "failure": failure, "time": time.perf_counter() - t0,
            "x": p.x.copy(), "kappa": kappa, "increment": kappa - previous,
            "points": p, "grid": scene.grid, "weak": p.state["sigma_y0"] < 1.0,
            "plastic_set": int(np.sum(p.state.get("plastic_zone", kappa > 0) > 0.5)),
            "phases": dict(solver.timer.totals)}


def summarise(r: dict, cells: int, model: str) -> dict:
    """The numbers of one run (band geometry, kappa, Newton, time), printed in one line."""
    band = band_geometry(r["x"], r["kappa"])
    active = band_geometry(r["x"], r["increment"])
    plastic = r["kappa"] != 0
    first = int(np.flatnonzero(np.array(r["rows"]["plastic_points"]) > 0)[0]) \
        if any(r["rows"]["plastic_points"]) else None
    rates = [q for q in r["rows"]["rate"] if q is not None]
    entry = {"cells": [cells, 2 * cells], "points": int(r["x"].shape[0]),
             "time": r["time"], "phases": r["phases"], "failure": r["failure"],
             **r["rows"], "band": band, "active_band": active,
             "kappa_max": float(r["kappa"].max()),
             "kappa_max_at": r["x"][int(np.argmax(r["kappa"]))].tolist(),
             "kappa_min": float(r["kappa"].min()),
             "negative_kappa_points": int(np.count_nonzero(r["kappa"] < 0)),
             "plastic_set": r["plastic_set"],
             "plastic_points": int(np.count_nonzero(plastic)),
             "first_plastic_step": None if first is None else first + 1,
             "rate_min": min(rates) if rates else None,
             "rate_median": float(np.median(rates)) if rates else None}
    failed = "" if r["failure"] is None else f", fails at step {r['failure']['step']}"
    print(f"{model:8s} {cells:3d} x {2 * cells:3d}: {len(r['rows']['u'])} steps{failed}"
          f" in {r['time']:.0f} s; angle {band['angle']:.1f} deg, width (2 FWHM) "
          f"{band['width_half']:.3f}, support {band['width_support']:.3f}, active "
          f"{active['width_half']:.3f}; kappa in [{entry['kappa_min']:.2e}, "
          f"{entry['kappa_max']:.2e}], {entry['negative_kappa_points']} points < 0; "
          f"Newton order min {entry['rate_min'] or np.nan:.2f}", flush=True)
    return entry


# %% [markdown]
# ## Run, measure, picture

# %%
def main(out: str | Path = "results/shear_band", screenshot: bool = True,
         images: str | Path | None = None, grids=GRIDS,
         models=("gradient", "local")) -> dict:
    """Run ``models`` (gradient and/or local) on ``grids`` (cells across the width), measure
    the bands, draw the figures; write shear_band.json (everything) and result.json (the key
    numbers with their provenance)."""
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    t_start = time.perf_counter()
    results: dict = {"grids": list(grids), "band_width": BAND_WIDTH, "H": H,
                     "c": GradientPlasticity.from_band_width(BAND_WIDTH, H).c,
                     "imperfection": IMPERFECTION, "points_per_cell": POINTS_PER_CELL,
                     "displacements": list(DISPLACEMENTS), "rows": list(ROWS)}
    runs: dict = {model: {} for model in models}
    for model in models:
        results[model] = {}
        for cells in grids:
            r = run(shear_band_block(cells, gradient=model == "gradient").scene)
            runs[model][cells] = r
            if is_root():
                results[model][str(cells)] = summarise(r, cells, model)
    if not is_root():
        return {}
    for model in models:
        widths = [results[model][str(n)]["band"]["width_half"] for n in grids]
        results[model]["width_half_by_grid"] = widths
        results[model]["width_ratio_to_w"] = [w / BAND_WIDTH for w in widths]
    if screenshot:
        _pictures(runs, out, grids)
    _figure(runs, results, out / "shear_band_curves.png", grids)
    results["time"] = time.perf_counter() - t_start
    print(f"total {results['time']:.0f} s")
    save_results(out, "shear_band", results)
    write_result(out, key_numbers(results, grids, models), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in ("shear_band_curves.png", "shear_band_bands.png"):
            if (out / name).exists():
                shutil.copy(out / name, Path(images))
    return results


def key_numbers(results: dict, grids, models) -> dict:
    """The numbers the documentation quotes (results/shear_band/result.json): per model and
    grid the band width normal to the band (2 x FWHM, against w = 2 pi l for the gradient
    model), the full plastic width, the angle, the end force and whether every step
    converged."""
    out: dict = {"demo": "shear_band", "reference": "gradient band width w = 2 pi l",
                 "band_width": BAND_WIDTH, "models": {}}
    for model in models:
        out["models"][model] = {}
        for n in grids:
            entry = results[model][str(n)]
            band = entry["band"]
            forces = entry["force"]
            peak = int(np.argmax(forces)) if forces else None
            out["models"][model][f"{n}x{2 * n}"] = {
                "points": entry["points"], "width_half": band["width_half"],
                "width_half_over_w": band["width_half"] / BAND_WIDTH,
                "width_half_spread": band.get("width_half_spread"),
                "width_support": band["width_support"],
                "active_width_half": entry["active_band"]["width_half"],
                "angle_deg": band["angle"], "intercept": band["intercept"],
                "peak_force": None if peak is None else forces[peak],
                "peak_force_at_u": None if peak is None else entry["u"][peak],
                "end_force": forces[-1] if forces else None,
                "kappa_max": entry["kappa_max"], "kappa_min": entry["kappa_min"],
                "negative_kappa_points": entry["negative_kappa_points"],
                "newton_iterations": int(sum(entry["iterations"])),
                "cuts": int(sum(entry["cuts"])), "steps": len(entry["u"]),
                "failure": entry["failure"], "time_s": entry["time"]}
    return out


def _pictures(runs: dict, out: Path, grids) -> None:
    """A PyVista picture of kappa per run, and all of them tiled in one figure."""
    from gimpx.plot import plot_points

    files = {}
    for model, by_grid in runs.items():
        for cells, r in by_grid.items():
            path = out / f"shear_band_{model}_{cells}.png"
            plotter = plot_points(r["points"], "eq_plastic_strain", screenshot=path,
                                  title=f"{model}, {cells} x {2 * cells}", cmap="magma",
                                  window_size=(600, 1000))
            plotter.close()
            files[model, cells] = path
    fig, axes = plt.subplots(len(runs), len(grids), figsize=(3.2 * len(grids), 10.5),
                             squeeze=False)
    for i, model in enumerate(runs):
        for j, cells in enumerate(grids):
            ax = axes[i, j]
            ax.imshow(plt.imread(files[model, cells]))
            ax.set_axis_off()
    fig.suptitle("equivalent plastic strain at the last step (top: gradient, w = "
                 f"{BAND_WIDTH}; bottom: local)")
    fig.tight_layout()
    fig.savefig(out / "shear_band_bands.png", dpi=110)
    plt.close(fig)


def _figure(runs: dict, results: dict, path: Path, grids) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    (a0, a1), (a2, a3) = axes
    colors = plt.cm.viridis(np.linspace(0.0, 0.8, len(grids)))
    for cells, color in zip(grids, colors, strict=True):
        for model, style in (("gradient", "o-"), ("local", "s--")):
            if model not in runs:
                continue
            rows = runs[model][cells]["rows"]
            a0.plot(np.array(rows["u"]) * 1e3, rows["force"], style, ms=3, color=color,
                    label=f"{model}, {cells} x {2 * cells}")
        for model, ax in (("gradient", a2), ("local", a3)):
            if model not in runs:
                continue
            r = runs[model][cells]
            g = results[model][str(cells)]["band"]
            if np.isfinite(g["angle"]):
                d, k = normal_profile(r["x"], r["kappa"], g)
                ax.plot(d, k, ".", ms=2, color=color,
                        label=f"{cells} x {2 * cells}: 2 FWHM = {g['width_half']:.3f}")
    a0.set_xlabel("top displacement (1e-3)")
    a0.set_ylabel("platen force / W")
    a0.set_title("load-displacement")
    a0.legend(fontsize=7)
    h = 1.0 / np.array(grids)
    for model, style in [(m, s) for m, s in (("gradient", "o-"), ("local", "s--"))
                         if m in runs]:
        def width(n, key, model=model):  # a failed run ends before the last step: none
            entry = results[model][str(n)]
            return np.nan if entry["failure"] is not None else entry["band"][key]

        a1.plot(h, [width(n, "width_half") for n in grids], style, label=f"{model}: 2 FWHM")
        a1.plot(h, [width(n, "width_support") for n in grids], style[0] + ":",
                label=f"{model}: kappa > 0")
    a1.axhline(BAND_WIDTH, color="k", lw=0.8, label="2 pi l")
    a1.set_xscale("log")
    a1.set_xlabel("cell size h")
    a1.set_ylabel("band width normal to the band")
    a1.set_title("band width under refinement")
    a1.legend(fontsize=7)
    d = np.linspace(-BAND_WIDTH / 2, BAND_WIDTH / 2, 100)
    a2.plot(d, 0.5 * (1 + np.cos(2 * np.pi * d / BAND_WIDTH)), "k-", lw=1,
            label="(1 + cos 2 pi d / w) / 2")
    for ax, model in ((a2, "gradient"), (a3, "local")):
        ax.set_xlim(-0.6, 0.6)
        ax.set_xlabel("distance d from the centre line, normal to the band")
        ax.set_ylabel("kappa / peak of its row")
        ax.set_title(f"{model}: kappa across the band ({ROWS[0]} <= y <= {ROWS[1]})")
        if model in runs:
            ax.legend(fontsize=7, markerscale=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grids", type=int, nargs="+", default=list(GRIDS),
                        help="cells across the width, one run per value and model "
                             f"(default {' '.join(map(str, GRIDS))})")
    parser.add_argument("--models", nargs="+", default=["gradient", "local"],
                        choices=["gradient", "local"], help="the models to run (default both)")
    parser.add_argument("--out", default="results/shear_band")
    args = parser.parse_args()
    default = tuple(args.grids) == GRIDS and len(args.models) == 2
    main(out=args.out, grids=tuple(args.grids), models=tuple(args.models),
         images=Path(__file__).resolve().parents[1] / "docs" / "images" if default else None)
