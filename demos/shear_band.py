# %% [markdown]
# # A shear band in plane-strain compression far past the peak: gradient against local
#
# A von Mises block W x H = 1 x 2 (E = 1000, nu = 0.3, sigma_y = 1, linear softening
# H = -20 down to a residual yield stress 0.3) is compressed between smooth platens: rollers
# on x = 0 (a symmetry plane) and on y = 0 (a smooth base), and a prescribed vertical
# displacement of the top y = 2 with the horizontal one free (a smooth platen). Three columns
# of empty cells beyond the free side x = 1 let the material spread; the points move and the
# kinematics are finite strain (``gimpx.FiniteStrain``), 3 x 3 points per cell (the C1
# Hermite field needs at least 3 per direction). An imperfection, the square x, y < 0.1 at
# the corner, yields at 0.9 (:func:`gimpx.problems.shear_band_block` with
# :data:`gimpx.problems.SHEAR_BAND_LARGE`).
#
# The loading (:func:`gimpx.problems.shear_band_displacements`): one elastic step to a top
# displacement of 1.8e-3, 5 steps of 2e-4 over the peak (about 2.6e-3), then steps of 1e-3.
# The platen is a grid plane: with moving points the material leaves it, and the run stops
# with a clear message once the top nodes keep too little support (about half a cell), so
# each grid can go to about h / 2: ``END`` (1.58e-2) is below half a cell of 30 x 60, the
# finest grid run (``--grids 30``, a separate run; ``--end`` for other ends). The bands of all
# grids are compared at ``COMPARE_AT`` = 9.8e-3 too.
#
# **Gradient model**: ``GradientPlasticity.from_band_width(0.3, -20)``: the c for which the 1D
# plastic zone of linear softening is 2a = w = 0.3 wide, with the default coupling modulus
# H_chi = 10 |H|. Across a developed band the stress is nearly uniform, so the 1D closed form
# applies along the normal d: kappa = A (1 + cos(k d) / |cos theta|) for |d| < a
# (:meth:`GradientPlasticity.zone`), whose 2 x (full width at half maximum) is
# 4 arccos((1 - |cos theta|) / 2) / k = 1.096 w (``WIDTH_HALF_EXACT``). It holds while the
# yield stress is above its floor (kappa < 0.7 / 20 = 0.035).
#
# **What is measured** (:func:`gimpx.problems.band_geometry`), in the reference
# configuration (rows of points with the same initial y): on each row in a y range the
# profile of the equivalent plastic strain kappa; its peak is the centre of the band on that
# row and a straight line through the centres gives the angle theta from the x axis. Band
# width, normal to the band: ``width_half`` = 2 x FWHM x sin(theta) and ``width_support``
# (the extent of kappa > 1e-3 of the peak plus one point spacing) x sin(theta). Two y ranges
# are measured: 0.3-0.75 (a band from the weak corner at 45 degrees) and 1.25-1.7 (its mirror
# image, a band from the top corner at the symmetry plane); the one with more measured rows
# is the band. The same on the kappa increment of the last step (the active band), and each
# step's Kuhn-Tucker report of the gradient term (``record.terms``).

# %%
"""Plane-strain shear band far past the peak (moving points, finite strain): band angle, band
width under refinement, load-displacement, Kuhn-Tucker, gradient against local plasticity."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx.gradient import MODULUS_FACTOR, GradientPlasticity  # noqa: E402
from gimpx.problems import (  # noqa: E402
    SHEAR_BAND_IMPERFECTION,
    SHEAR_BAND_LARGE,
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
    shear_band_displacements,
    write_result,
)
from gimpx.solver import Solver, convergence_rate  # noqa: E402

GRIDS = (10, 20)  # cells across the width (the height has twice as many)
BAND_WIDTH = SHEAR_BAND_WIDTH  # 2a = w of the gradient model's 1D zone
H = SHEAR_BAND_LARGE["hardening"]
RESIDUAL = SHEAR_BAND_LARGE["residual_yield"]
IMPERFECTION = SHEAR_BAND_IMPERFECTION  # side of the weak square at the corner
POINTS_PER_CELL = SHEAR_BAND_POINTS_PER_CELL
END = 1.58e-2  # the last top displacement: below half a cell of 30 x 60 (the finest run)
COMPARE_AT = 9.8e-3  # the top displacement at which the bands of all grids are compared
#: the y ranges of the rows of points (initial positions) where the band is measured: a band
#: from the weak corner (0, 0) and its mirror image from the top corner (0, 2)
RANGES = {"lower": SHEAR_BAND_ROWS, "upper": (2.0 - SHEAR_BAND_ROWS[1], 2.0 - SHEAR_BAND_ROWS[0])}
TOP = SHEAR_BAND_TOP  # the name of the platen condition: its reaction is reported under it
KUHN_TUCKER = ("max_yield_elastic", "min_increment", "max_consistency", "balance",
               "plastic_points")


def width_half_exact(width: float = BAND_WIDTH, hardening: float = H) -> float:
    """2 x FWHM of the 1D zone's profile 1 + cos(k d) / |cos theta|: its half maximum is at
    cos(k d) = (1 - |cos theta|) / 2 (:meth:`GradientPlasticity.zone`)."""
    term = GradientPlasticity.from_band_width(width, hardening)
    k, theta = GradientPlasticity.zone(term.c, hardening, MODULUS_FACTOR * -hardening)
    return float(4.0 * np.arccos((1.0 - abs(np.cos(theta))) / 2.0) / k)


WIDTH_HALF_EXACT = width_half_exact()


def measure_band(x0: np.ndarray, kappa: np.ndarray) -> dict:
    """:func:`band_geometry` on both y ranges (``RANGES``); the one with more measured rows
    is the band (``which``), and ``intercept_top`` is its centre line's x at y = 2."""
    bands = {name: band_geometry(x0, kappa, rows) for name, rows in RANGES.items()}
    which = max(bands, key=lambda n: bands[n]["rows"])
    band = dict(bands[which])
    band["which"] = which
    band["intercept_top"] = band["intercept"] + 2.0 * band["slope"]
    return band


# %% [markdown]
# ## Running step by step
#
# Per step: the top displacement, the platen force (the vertical reaction of the top, per
# unit thickness), Newton iterations, cuts, the observed Newton order of the last iterations
# (:func:`gimpx.solver.convergence_rate`), the number of points that flowed and the gradient
# term's Kuhn-Tucker report. At ``COMPARE_AT`` the band is measured. A step that fails ends
# the run; what converged is kept.

# %%
def run(scene: gimpx.Scene, displacements) -> dict:
    scene.validate()
    solver = Solver(scene)
    total = float(max(displacements))
    rows: dict[str, list] = {k: [] for k in ("u", "force", "iterations", "cuts", "rate",
                                             "step_time", "plastic_points")}
    reports: dict[str, list] = {k: [] for k in KUHN_TUCKER}
    comm = scene.grid.comm
    failure, at_compare = None, None
    t0 = time.perf_counter()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        previous = solver.points.state["eq_plastic_strain"].copy()
        previous_ids = solver.points.ids.copy()
        try:
            record = solver.advance(float(lam), k)
        except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
            failure = {"step": k, "u": float(lam * total), "reason": str(exc)}
            break
        plastic_points = int(rank_sum(comm, np.count_nonzero(
            solver.points.state["eq_plastic_strain"])))  # over all the ranks
        try:
            rate = convergence_rate(record.residuals) if plastic_points else None
        except ValueError:
            rate = None
        u = float(lam * total)
        rows["u"].append(u)
        rows["force"].append(float(-record.reactions[TOP][1]))
        rows["iterations"].append(record.iterations)
        rows["cuts"].append(record.cuts)
        rows["rate"].append(rate)
        rows["step_time"].append(record.wall_time)
        rows["plastic_points"].append(plastic_points)
        report = record.terms.get("gradient_plasticity")
        if report is not None:
            for key in KUHN_TUCKER:  # -inf (no point stayed elastic) is stored as None
                value = float(report[key])
                reports[key].append(value if np.isfinite(value) else None)
        if abs(u - COMPARE_AT) < 1e-9:
            p = gathered(solver)
            if p is not None:
                at_compare = {"u": u, "kappa_max": float(p.state["eq_plastic_strain"].max()),
                              "band": measure_band(p.x0, p.state["eq_plastic_strain"])}
    p = gathered(solver)  # all the points on rank 0, None on the others
    previous = gathered_values(comm, previous_ids, previous)  # in the order of p
    out = {"rows": rows, "failure": failure, "time": time.perf_counter() - t0,
           "kuhn_tucker": reports if reports["balance"] else None, "at_compare": at_compare}
    if p is None:  # the other ranks: the load-displacement rows only
        return out
    kappa = p.state["eq_plastic_strain"].copy()
    if failure is not None:  # the failed step changed nothing: no last increment
        previous = kappa
    return {**out, "x": p.x.copy(), "x0": p.x0.copy(), "kappa": kappa,
            "increment": kappa - previous, "points": p,
            "phases": dict(solver.timer.totals)}


def summarise(r: dict, cells: int, model: str) -> dict:
    """The numbers of one run (band geometry, kappa, Kuhn-Tucker, Newton, time), printed in
    one line."""
    band = measure_band(r["x0"], r["kappa"])
    active = measure_band(r["x0"], r["increment"])
    plastic = r["kappa"] != 0
    first = int(np.flatnonzero(np.array(r["rows"]["plastic_points"]) > 0)[0]) \
        if any(r["rows"]["plastic_points"]) else None
    rates = [q for q in r["rows"]["rate"] if q is not None]
    kt = r["kuhn_tucker"]
    worst = None if kt is None else {
        "max_yield_elastic": max((v for v in kt["max_yield_elastic"] if v is not None),
                                 default=None),
        "min_increment": min(kt["min_increment"]),
        "max_consistency": max(kt["max_consistency"]),
        "max_balance": max(kt["balance"])}
    entry = {"cells": [cells, 2 * cells], "points": int(r["x"].shape[0]),
             "time": r["time"], "phases": r["phases"], "failure": r["failure"],
             **r["rows"], "band": band, "active_band": active,
             "at_compare": r["at_compare"], "kuhn_tucker_per_step": kt, "kuhn_tucker": worst,
             "kappa_max": float(r["kappa"].max()),
             "kappa_max_at": r["x0"][int(np.argmax(r["kappa"]))].tolist(),
             "kappa_min": float(r["kappa"].min()),
             "negative_kappa_points": int(np.count_nonzero(r["kappa"] < 0)),
             "plastic_points": int(np.count_nonzero(plastic)),
             "largest_x": float(r["x"][:, 0].max()),
             "first_plastic_step": None if first is None else first + 1,
             "rate_min": min(rates) if rates else None,
             "rate_median": float(np.median(rates)) if rates else None}
    failed = "" if r["failure"] is None else f", fails at step {r['failure']['step']}"
    compare = r["at_compare"]["band"]["width_half"] if r["at_compare"] else np.nan
    print(f"{model:8s} {cells:3d} x {2 * cells:3d}: {len(r['rows']['u'])} steps{failed}"
          f" in {r['time']:.0f} s; band ({band['which']}) angle {band['angle']:.1f} deg, "
          f"width (2 FWHM) {band['width_half']:.3f}, support {band['width_support']:.3f}, "
          f"active {active['width_half']:.3f}, at u = {COMPARE_AT:g}: {compare:.3f}; kappa "
          f"in [{entry['kappa_min']:.2e}, {entry['kappa_max']:.2e}]; Kuhn-Tucker {worst}",
          flush=True)
    return entry


# %% [markdown]
# ## Run, measure, picture

# %%
def main(out: str | Path = "results/shear_band", screenshot: bool = True,
         images: str | Path | None = None, grids=GRIDS,
         models=("gradient", "local"), end: float = END) -> dict:
    """Run ``models`` (gradient and/or local) on ``grids`` (cells across the width) to the
    top displacement ``end``, measure the bands, draw the figures; write shear_band.json
    (everything) and result.json (the key numbers with their provenance)."""
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    t_start = time.perf_counter()
    displacements = shear_band_displacements(end)
    term = GradientPlasticity.from_band_width(BAND_WIDTH, H)
    results: dict = {"grids": list(grids), "band_width": BAND_WIDTH, "H": H,
                     "residual_yield": RESIDUAL, "c": term.c,
                     "modulus": MODULUS_FACTOR * -H, "width_half_exact": WIDTH_HALF_EXACT,
                     "imperfection": IMPERFECTION, "points_per_cell": POINTS_PER_CELL,
                     "displacements": list(displacements), "compare_at": COMPARE_AT,
                     "ranges": RANGES, **{k: v for k, v in SHEAR_BAND_LARGE.items()}}
    runs: dict = {model: {} for model in models}
    for model in models:
        results[model] = {}
        for cells in grids:
            scene = shear_band_block(cells, gradient=model == "gradient",
                                     displacements=displacements, **SHEAR_BAND_LARGE).scene
            r = run(scene, displacements)
            runs[model][cells] = r
            if is_root():
                results[model][str(cells)] = summarise(r, cells, model)
    if not is_root():
        return {}
    for model in models:
        widths = [results[model][str(n)]["band"]["width_half"] for n in grids]
        results[model]["width_half_by_grid"] = widths
        results[model]["width_half_at_compare_by_grid"] = [
            None if results[model][str(n)]["at_compare"] is None
            else results[model][str(n)]["at_compare"]["band"]["width_half"] for n in grids]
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
    grid the band width normal to the band (2 x FWHM, against the 1D closed form's
    ``width_half_exact``) at the end and at ``compare_at``, the full plastic width, the angle,
    peak and end force, the worst Kuhn-Tucker report over the steps, and whether every step
    converged."""
    out: dict = {"demo": "shear_band",
                 "reference": "2 x FWHM of the 1D zone of linear softening (width_half_exact)",
                 **{k: results[k] for k in ("band_width", "H", "residual_yield", "c", "modulus",
                                            "width_half_exact", "compare_at")},
                 "end": results["displacements"][-1], "models": {}}
    for model in models:
        out["models"][model] = {}
        for n in grids:
            entry = results[model][str(n)]
            band = entry["band"]
            forces = entry["force"]
            peak = int(np.argmax(forces)) if forces else None
            compare = entry["at_compare"]
            out["models"][model][f"{n}x{2 * n}"] = {
                "points": entry["points"], "width_half": band["width_half"],
                "width_half_over_exact": band["width_half"] / results["width_half_exact"],
                "width_half_spread": band.get("width_half_spread"),
                "width_support": band["width_support"],
                "active_width_half": entry["active_band"]["width_half"],
                "angle_deg": band["angle"], "band_from": band["which"],
                "intercept": band["intercept"], "intercept_top": band["intercept_top"],
                "width_half_at_compare": None if compare is None
                else compare["band"]["width_half"],
                "angle_at_compare": None if compare is None else compare["band"]["angle"],
                "kappa_max_at_compare": None if compare is None else compare["kappa_max"],
                "peak_force": None if peak is None else forces[peak],
                "peak_force_at_u": None if peak is None else entry["u"][peak],
                "end_force": forces[-1] if forces else None,
                "end_u": entry["u"][-1] if forces else None,
                "kappa_max": entry["kappa_max"], "kappa_min": entry["kappa_min"],
                "largest_x": entry["largest_x"], "kuhn_tucker": entry["kuhn_tucker"],
                "newton_iterations": int(sum(entry["iterations"])),
                "max_newton_iterations": max(entry["iterations"], default=None),
                "cuts": int(sum(entry["cuts"])), "steps": len(entry["u"]),
                "failure": entry["failure"], "time_s": entry["time"]}
    return out


def _pictures(runs: dict, out: Path, grids) -> None:
    """A PyVista picture of kappa per run (the deformed body), and all of them tiled."""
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
    fig.suptitle("equivalent plastic strain at the last step, deformed (top: gradient, w = "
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
                d, k = normal_profile(r["x0"], r["kappa"], g, RANGES[g["which"]])
                ax.plot(d, k, ".", ms=2, color=color,
                        label=f"{cells} x {2 * cells}: 2 FWHM = {g['width_half']:.3f}")
    a0.axvline(COMPARE_AT * 1e3, color="gray", lw=0.6, ls=":")
    a0.set_xlabel("top displacement (1e-3)")
    a0.set_ylabel("platen force / W")
    a0.set_title("load-displacement")
    a0.legend(fontsize=7)
    h = 1.0 / np.array(grids)
    for model, style in [(m, s) for m, s in (("gradient", "o-"), ("local", "s--"))
                         if m in runs]:
        by = results[model]
        a1.plot(h, by["width_half_by_grid"], style, label=f"{model}: 2 FWHM, end")
        a1.plot(h, [np.nan if v is None else v for v in by["width_half_at_compare_by_grid"]],
                style[0] + ":", label=f"{model}: 2 FWHM at u = {COMPARE_AT:g}")
    a1.axhline(WIDTH_HALF_EXACT, color="k", lw=0.8, label="1D closed form (2 FWHM)")
    if len(grids) > 1:
        a1.set_xscale("log")
    a1.set_xlabel("cell size h")
    a1.set_ylabel("band width normal to the band")
    a1.set_title("band width under refinement")
    a1.legend(fontsize=7)
    term = GradientPlasticity.from_band_width(BAND_WIDTH, H)
    k, theta = GradientPlasticity.zone(term.c, H, MODULUS_FACTOR * -H)
    d = np.linspace(-theta / k, theta / k, 100)
    c = abs(np.cos(theta))
    a2.plot(d, (1 + np.cos(k * d) / c) / (1 + 1 / c), "k-", lw=1, label="1D closed form")
    for ax, model in ((a2, "gradient"), (a3, "local")):
        ax.set_xlim(-0.6, 0.6)
        ax.set_xlabel("distance d from the centre line, normal to the band")
        ax.set_ylabel("kappa / peak of its row")
        ax.set_title(f"{model}: kappa across the band (rows of the measured range)")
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
    parser.add_argument("--end", type=float, default=END,
                        help=f"the last top displacement (default {END:g}; below half a cell "
                             "of the finest grid)")
    parser.add_argument("--out", default="results/shear_band")
    args = parser.parse_args()
    default = tuple(args.grids) == GRIDS and len(args.models) == 2
    main(out=args.out, grids=tuple(args.grids), models=tuple(args.models), end=args.end,
         images=Path(__file__).resolve().parents[1] / "docs" / "images" if default else None)
