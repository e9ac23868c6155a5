# %% [markdown]
# # A regularised shear band to 20 % axial strain: plane-strain compression at finite strain
#
# The softening von Mises block of `demos/shear_band.py` (W x H = 1 x 2, E = 1000, nu = 0.3,
# sigma_y = 1, H = -20 down to a residual yield stress of 0.3, a weak corner square of side
# 0.1 at sigma_y0 = 0.9; 3 x 3 points per cell, uGIMP), now as an MPM computation: moving
# points, Hencky finite strain (`gimpx.FiniteStrain()`), empty cells beside the free side so
# that the block can spread and its upper part slide off along the band, and a smooth top
# platen that follows the material (`gimpx.ParticleDisplacement` on the top row of
# particles, at their upper faces). It is pushed down by 0.4 = 20 % of H in 20 output steps;
# the solver sub-steps each of them adaptively (`[solver] adaptive = true`: halve after a
# failure, grow after easy sub-steps).
#
# **Gradient model**: `GradientPlasticity.from_band_width(0.2, -20)`, the micromorphic form
# of de Borst & Muehlhaus (docs/gradient_plasticity.md): the 1D softening zone of this c is
# 0.2 wide, a fifth of the block's width (`--width` for another; at 0.4 the zone spreads
# over much of the block). Where the micro-force exceeds a
# point's strength above the residual one, its regularised yield stress is floored at the
# residual strength (`floored_points` in the Kuhn-Tucker report). **Local model**: the same
# block without it.
#
# **What is measured.** The platen force per unit width against the top displacement; the
# band of the points whose plastic strain exceeds half its largest value, in the reference
# configuration (the points' initial positions and volumes) and in the current one: its
# angle (the principal axis), its length along it and its width = area / length
# (`gimpx.problems.band_by_area`), also for the last output step's increment; the Newton
# iterations of every sub-step and the observed order of the last iterations of the
# sub-steps past the peak, on passes where no point changed its status (flowed, floored,
# at the residual strength: a fixed plastic set) and whose merits stay 100 times above the
# run's round-off floor (the median merit at which its sub-steps converged); every pass's
# merits and status changes are stored (the order is also given over every pass, a status
# change at its last iterations allowed); the Kuhn-Tucker report of every step. On four
# grids (20, 24, 28 and 32 cells across the width, w / h = 4 to 6.4) the force at 5, 10
# and 20 % and the band width at the first output steps at or past them (5.07, 10.05 and
# 20 %) are fitted by
# q(h) = q_0 + C h^p (three parameters, four grids: one degree of freedom left, whose
# residual is reported), for the gradient model; the local model's band width follows h.
#
# Run: `python demos/compression_band.py` (all grids; `--grids 8 12` for some, `--merge` to
# join runs made in separate processes; the result is `results/compression_band/`, stored as
# `docs/results/compression_band.json`, the pictures `docs/images/compression_band_*.png`).

# %%
"""Plane-strain compression to 20 % axial strain with a regularised band (finite strain,
moving points, a following platen, adaptive sub-steps)."""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx import problems  # noqa: E402
from gimpx.errors import ConvergenceError, GimpxError  # noqa: E402
from gimpx.solver import Solver  # noqa: E402

GRIDS = (20, 24, 28, 32)
LOCAL_GRIDS = (20, 24, 28)
TOTAL = 0.4  # top displacement: 20 % of H = 2
STEPS = 20  # output steps (the solver sub-steps them)
WIDTH = 0.2  # the 1D zone width of the gradient model
HARDENING = -20.0
RESIDUAL = 0.3
FIT_AT = (0.1, 0.2, 0.4)  # top displacements where the force is fitted (5, 10, 20 %)
ROOT = Path(__file__).resolve().parents[1]


def block(cells: int, gradient: bool, total: float = TOTAL, steps: int = STEPS,
          width: float = WIDTH):
    """The block of the demo on a grid of ``cells`` across the width (``width``: the 1D zone
    width of the gradient model)."""
    displacements = [0.002] + list(np.linspace(0.002, total, steps + 1)[1:])
    problem = problems.shear_band_block(
        cells, gradient=gradient, width=width, hardening=HARDENING,
        displacements=displacements, empty_cells=cells // 2 + 2, residual_yield=RESIDUAL,
        move_points=True, finite_strain=True, following_platen=True)
    scene = problem.scene
    scene.solver.adaptive = True
    scene.solver.max_cuts = 8
    scene.solver.line_search = 8
    return problem


#: a triple of merits counts for the observed order when all three exceed this factor times
#: the run's round-off floor (the median merit at which its sub-steps past the peak converged)
CLEAR_OF_FLOOR = 100.0


def merits(residuals: list[float], balances: list[float] | None = None) -> list[float]:
    """The merit of each Newton iteration of a sub-step: the displacement residual, or with
    the gradient model the larger of it and the micro-force balance (relative)."""
    if balances is not None and len(balances) == len(residuals):
        return [max(a, b) for a, b in zip(residuals, balances, strict=True)]
    return list(residuals)


def observed_order(merit: list[float], changes: list[int] | None, floor: float) -> float:
    """The order p of a sub-step's last three consecutive Newton iterations whose merits
    all exceed :data:`CLEAR_OF_FLOOR` x ``floor`` (r_c = C r_b^p from r_a > r_b > r_c:
    p = log(r_c / r_b) / log(r_b / r_a)), on a pass with a fixed plastic set: no point
    changed its status (flowed, floored, at the residual strength) at the iterations b and
    c (``changes``, one count per iteration). NaN if there is no such triple.

    Args:
        merit: the merits of the iterations 0..n (:func:`merits`).
        changes: the status changes per iteration, or None (not recorded: not counted).
        floor: the round-off floor of the run's merits.

    Returns:
        p, or NaN.
    """
    if changes is None or len(changes) != len(merit):
        return float("nan")
    big = [k for k in range(1, len(merit)) if merit[k] > CLEAR_OF_FLOOR * floor]
    if len(big) < 3:
        return float("nan")
    a, b, c = big[-3:]
    if b != a + 1 or c != b + 1 or not merit[a] > merit[b] > merit[c]:
        return float("nan")
    if changes[b] or changes[c]:
        return float("nan")
    return float(np.log(merit[c] / merit[b]) / np.log(merit[b] / merit[a]))


def newton_orders(passes: list[dict], fixed_set: bool = True
                  ) -> tuple[float | None, list[float]]:
    """The round-off floor of a run (the median of the last merits of its passes) and the
    observed order of each pass (:func:`observed_order`; NaN where none).

    Args:
        passes: ``{"merit", "changes"}`` per sub-step.
        fixed_set: count only passes with a fixed plastic set at the triple; False: every
            pass (a status change at its last iterations allowed).

    Returns:
        (floor or None without passes, orders).
    """
    if not passes:
        return None, []
    floor = float(np.median([p["merit"][-1] for p in passes]))
    return floor, [observed_order(p["merit"], p["changes"] if fixed_set
                                  else [0] * len(p["merit"]), floor) for p in passes]


def run(cells: int, gradient: bool, total: float = TOTAL, steps: int = STEPS,
        stages: tuple[float, ...] = (0.1, 0.2, 0.4), width: float = WIDTH) -> dict:
    """Run one grid and model; returns the curve, the band, the Newton record and the
    points at the first output step at or past each of ``stages`` (top displacements)."""
    problem = block(cells, gradient, total, steps, width)
    scene = problem.scene
    solver = Solver(scene)
    total_u = float(max(problem.parameters["displacements"]))
    rows: dict = {"cells": cells, "gradient": gradient, "u": [0.0], "force": [0.0],
                  "substeps": [], "passes": [], "kuhn_tucker": [], "failure": None,
                  "kept": []}
    t0 = time.perf_counter()
    peak = 0.0
    waiting = sorted(stages)
    kappa_before = solver.points.state["eq_plastic_strain"].copy()
    try:
        for k, factor in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(factor, k)
            u = factor * total_u
            force = -record.reactions[problems.SHEAR_BAND_TOP][1]
            rows["u"].append(u)
            rows["force"].append(force)
            peak = max(peak, force)
            past = force < peak
            start = 0
            report = record.terms.get("gradient_plasticity") or {}
            passes = report.pop("passes", None) or [{}] * len(record.substeps)
            for n, newton in zip(record.substeps, passes, strict=True):
                if past:
                    rows["substeps"].append(n)
                    merit = merits(record.residuals[start:start + n + 1],
                                   newton.get("balances"))
                    rows["passes"].append({"merit": [float(f"{m:.3e}") for m in merit],
                                           "changes": newton.get("set_changes")})
                start += n + 1
            rows["kuhn_tucker"].append(record.terms.get("gradient_plasticity"))
            kappa_now = solver.points.state["eq_plastic_strain"]
            rows["active"] = kappa_now - kappa_before  # the last output step's increment
            kappa_before = kappa_now.copy()
            while waiting and u >= waiting[0] - 1e-9:  # the first output step at a stage
                rows["kept"].append((waiting.pop(0), u, solver.points.copy()))
            print(f"  {cells} cells {'gradient' if gradient else 'local'}: u = {u:.3f}, "
                  f"F = {force:.4f}, sub-steps {record.substeps}", flush=True)
    except ConvergenceError as exc:
        rows["failure"] = problems.failure_reason(exc)
    except GimpxError as exc:  # e.g. points pushed out of the grid: recorded, not fatal
        rows["failure"] = str(exc)
    rows["time_s"] = time.perf_counter() - t0
    points = solver.points
    kappa = points.state["eq_plastic_strain"]
    active = rows.pop("active", np.zeros_like(kappa))
    rows["band"] = problems.band_by_area(points.x0, points.volume0, kappa)
    rows["band_at"] = {f"{stage:g}": {"u": u, **problems.band_by_area(
        kept.x0, kept.volume0, kept.state["eq_plastic_strain"])}
        for stage, u, kept in rows["kept"]}
    rows["active_band"] = problems.band_by_area(points.x0, points.volume0, active)
    rows["band_current"] = problems.band_by_area(points.x, points.volume, kappa)
    rows["kappa_max"] = float(kappa.max())
    solver.close()
    return rows


def fit(h: np.ndarray, q: np.ndarray) -> dict:
    """q(h) = q0 + C h^p through four (h, q): the best p on a grid of exponents (0.25..4),
    q0 and C by least squares for each; the residual is the misfit left (one degree of
    freedom)."""
    best = None
    for p in np.linspace(0.25, 4.0, 376):
        A = np.stack([np.ones_like(h), h**p], axis=1)
        coef, *_ = np.linalg.lstsq(A, q, rcond=None)
        misfit = float(np.linalg.norm(A @ coef - q))
        if best is None or misfit < best[0]:
            best = (misfit, p, coef)
    misfit, p, (q0, C) = best
    return {"limit": float(q0), "C": float(C), "order": float(p), "residual": misfit,
            "degrees_of_freedom_left": int(h.size - 3)}


def force_at(row: dict, u: float) -> float:
    """The platen force at top displacement u (linear between output steps; NaN if the run
    did not get there)."""
    us = np.array(row["u"])
    if us[-1] < u - 1e-12:
        return float("nan")
    return float(np.interp(u, us, row["force"]))


def summarise(runs: list[dict]) -> dict:
    out: dict = {"grids": {}}
    for r in runs:
        key = f"{'gradient' if r['gradient'] else 'local'}_{r['cells']}"
        floor, orders = newton_orders(r["passes"])
        orders = [o for o in orders if np.isfinite(o)]
        every = [o for o in newton_orders(r["passes"], fixed_set=False)[1] if np.isfinite(o)]
        kt = [k for k in r["kuhn_tucker"] if k]
        out["grids"][key] = {
            "cells": r["cells"], "gradient": r["gradient"], "u": r["u"], "force": r["force"],
            "reached_u": r["u"][-1], "failure": r["failure"], "time_s": r["time_s"],
            "band": r["band"], "band_at": r["band_at"], "active_band": r["active_band"],
            "band_current": r["band_current"], "kappa_max": r["kappa_max"],
            "median_iterations_past_peak": (float(np.median(r["substeps"]))
                                            if r["substeps"] else None),
            "substeps_past_peak": len(r["substeps"]),
            "median_observed_order": float(np.median(orders)) if orders else None,
            "order_sub_steps": len(orders),
            "min_observed_order": float(min(orders)) if orders else None,
            "median_observed_order_every_pass": float(np.median(every)) if every else None,
            "min_observed_order_every_pass": float(min(every)) if every else None,
            "order_every_pass_sub_steps": len(every),
            "round_off_floor": floor,
            "passes_past_peak": r["passes"],
            "max_floored_points": max((k.get("floored_points", 0) for k in kt), default=None),
            "force_at": {f"{u:g}": force_at(r, u) for u in FIT_AT},
            "max_yield_elastic": max((k["max_yield_elastic"] for k in kt), default=None),
            "min_increment": min((k["min_increment"] for k in kt), default=None),
            "max_consistency": max((k["max_consistency"] for k in kt), default=None),
        }
    return {**out, **fits(out["grids"])}


def fits(grids: dict) -> dict:
    """The fits over the gradient grids that reached the full displacement (at least four):
    the band width, the active band's width and the force at :data:`FIT_AT`.

    Args:
        grids: the per-grid summaries of :func:`summarise` (name -> record).

    Returns:
        ``fit_band_width``, ``fit_active_band_width``, ``fit_force`` and
        ``fit_band_width_at`` (the band width at the top displacements of
        :data:`FIT_AT`), or nothing.
    """
    grad = sorted((g for g in grids.values() if g["gradient"]
                   and g["reached_u"] >= TOTAL - 1e-9), key=lambda g: g["cells"])
    if len(grad) < 4:
        return {}
    h = np.array([1.0 / g["cells"] for g in grad])
    return {"fit_band_width": fit(h, np.array([g["band"]["width"] for g in grad])),
            "fit_active_band_width": fit(h, np.array([g["active_band"]["width"]
                                                      for g in grad])),
            "fit_force": {f"{u:g}": fit(h, np.array([g["force_at"][f"{u:g}"] for g in grad]))
                          for u in FIT_AT},
            "fit_band_width_at": {
                f"{u:g}": fit(h, np.array([g["band_at"][f"{u:g}"]["width"] for g in grad]))
                for u in FIT_AT if all(f"{u:g}" in g.get("band_at", {}) for g in grad)}}


def curve(runs: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for r in sorted(runs, key=lambda r: (not r["gradient"], r["cells"])):
        style = "-" if r["gradient"] else "--"
        label = f"{'gradient' if r['gradient'] else 'local'}, {r['cells']} cells"
        ax.plot(np.array(r["u"]) / 2.0 * 100, r["force"], style, label=label)
    ax.set_xlabel("nominal axial strain (%)")
    ax.set_ylabel("platen force per unit width / sigma_y")
    ax.set_title("plane-strain compression, finite strain, moving points")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def pictures(run_: dict, out: Path) -> list[str]:
    from gimpx.plot import plot_points

    names = []
    for _, u, points in run_["kept"]:
        name = (f"compression_band_{'gradient' if run_['gradient'] else 'local'}_"
                f"{run_['cells']}_{int(round(50 * u)):02d}.png")
        plotter = plot_points(points, field="eq_plastic_strain", screenshot=out / name,
                              cmap="magma", window_size=(700, 900),
                              title=f"{run_['cells']} cells, axial strain {50 * u:.0f} %")
        plotter.close()
        names.append(name)
    return names


def merge(parts: list[Path], out: str | Path = "results/compression_band") -> dict:
    """The result of several partial runs of this demo (their ``compression_band.json`` or
    ``compression_band_partial.json``), with the fits over all their gradient grids: the
    grids can run in separate processes; the curves of all of them are drawn
    (``compression_band_curve.png``)."""
    out = problems.prepare(out)
    started = problems.provenance()
    grids: dict = {}
    widths = set()
    for part in parts:
        path = Path(part)
        if path.is_dir():
            final = path / "compression_band.json"
            path = final if final.exists() else path / "compression_band_partial.json"
        data = json.loads(path.read_text())
        grids.update(data["grids"])
        widths.add(data.get("width", WIDTH))
    if len(widths) != 1:
        raise SystemExit(f"the runs to merge have different gradient widths {sorted(widths)}")
    result = {"demo": "compression_band", "total_displacement": TOTAL, "width": widths.pop(),
              "hardening": HARDENING, "residual_yield": RESIDUAL, "grids": grids,
              "merged_from": [str(p) for p in parts], **fits(grids)}
    curve(list(grids.values()), out / "compression_band_curve.png")
    problems.write_result(out, result, started)
    (out / "compression_band.json").write_text(json.dumps(result, indent=1))
    return result


def main(grids=GRIDS, local_grids=LOCAL_GRIDS, out: str | Path = "results/compression_band",
         screenshot: bool = True, images: Path | None = None, width: float = WIDTH) -> dict:
    out = problems.prepare(out)
    started = problems.provenance()
    runs = []
    for n, gradient in [(n, True) for n in grids] + [(n, False) for n in local_grids]:
        runs.append(run(n, gradient, width=width))
        partial = {"demo": "compression_band", "partial": True, "width": width,
                   **summarise(runs)}
        (out / "compression_band_partial.json").write_text(json.dumps(partial, indent=1))
    result = {"demo": "compression_band", "total_displacement": TOTAL, "width": width,
              "hardening": HARDENING, "residual_yield": RESIDUAL, **summarise(runs)}
    curve(runs, out / "compression_band_curve.png")
    names = ["compression_band_curve.png"]
    if screenshot:
        for r in runs:
            if r["cells"] in (min(grids), max(grids)) or not r["gradient"]:
                names += pictures(r, out)
    problems.write_result(out, result, started)
    (out / "compression_band.json").write_text(json.dumps(result, indent=1))
    if images is not None:
        images.mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, images)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grids", type=int, nargs="*", default=list(GRIDS))
    parser.add_argument("--local-grids", type=int, nargs="*", default=list(LOCAL_GRIDS))
    parser.add_argument("--out", default="results/compression_band")
    parser.add_argument("--width", type=float, default=WIDTH,
                        help="the 1D zone width of the gradient model")
    parser.add_argument("--images", default=str(ROOT / "docs" / "images"),
                        help="where the pictures are copied ('' for nowhere)")
    parser.add_argument("--merge", nargs="*", default=None,
                        help="merge the results of earlier runs (folders or files) instead")
    args = parser.parse_args()
    if args.merge:
        merge([Path(p) for p in args.merge], args.out)
    else:
        main(args.grids, args.local_grids, args.out,
             images=Path(args.images) if args.images else None, width=args.width)
