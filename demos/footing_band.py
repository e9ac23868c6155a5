# %% [markdown]
# # A rigid strip footing punched into a softening clay, with a regularised band
#
# Large-deformation failure with gradient plasticity: a rigid rough strip footing of width
# B = 1 pushed into a weightless softening von Mises (Tresca) clay, plane strain, half of it
# by symmetry (a roller on x = 0), the soil 3 B wide and 2 B deep (rollers on the far
# side and the base), with empty cells 0.5 B above the surface for the heave. The footing
# is a `gimpx.ParticleDisplacement` on the soil's top row of particles under the half-footing
# (x < B/2, u_x = 0 and u_y = -delta, imposed at their upper faces), which follows them down.
#
# **Why.** Past the peak a softening soil localises; without a length scale the band, and the
# load it carries, follow the grid. The gradient model gives the band a material width, so
# the load-penetration curve and the band should not depend on the cell size once the band
# is resolved. This demo runs the punch on three grids (h = B/8, B/12, B/16) to a
# penetration of 0.5 B.
#
# **Model.** VonMises(E = 1000, nu = 0.3, sigma_y = 1, H = -20, residual_yield = 0.3), so
# c_u = sigma_y / sqrt(3) and the strength falls to 0.3 of its peak at kappa = 0.035;
# `GradientPlasticity.from_band_width(0.4, -20)` (the 1D zone is 0.4 B wide: 3.2, 4.8 and
# 6.4 cells); Hencky finite strain (`gimpx.FiniteStrain()`), moving points, uGIMP with
# 3 x 3 points per cell; by default no F-bar, so the soil, nearly incompressible in plastic
# flow, locks somewhat (`--patch cell`: F-bar over the grid cells, which takes the gradient
# model for von Mises; stored apart, `docs/results/footing_band_fbar.json`). Adaptive
# sub-steps (`[solver] adaptive`, `max_cuts = 8`, `line_search = 8`) within the output steps.
#
# **What is measured.** q / c_u (the footing's reaction over the half-width B/2) against
# penetration / B; the peak, the smallest load after it and the residual load (the last
# output step); the penetration reached (a failed step stops the run, and its cause,
# `gimpx.problems.failure_reason`, is recorded); Newton iterations per sub-step; the
# Kuhn-Tucker report of every output step (its last sub-step), as maxima per run (largest
# f / sigma_y at the points that did not flow, largest |f| / sigma_y at those that flowed,
# the most floored points, the smallest Delta kappa); the heave (the highest point at the
# end); pictures of the deformed particles coloured by kappa at three stages.
#
# **Reference.** Prandtl's (2 + pi) c_u is the limit of the perfectly plastic soil; the
# softening soil's peak lies below its own discretisation's perfectly plastic limit, which
# is above Prandtl's by the locking of 3 x 3 points per cell without B-bar. Each grid is
# therefore also run with the soil perfectly plastic (H = 0, no gradient effect) to 0.02 B,
# past the softening soil's peak: its q there over (2 + pi) c_u is a lower bound of the
# locking factor of that grid (the curve still rises: no plateau).
#
# Run: `python demos/footing_band.py` (all grids; `--grids 8` for one; writes
# `results/footing_band/result.json`, copied to `docs/results/footing_band.json`, and the
# pictures `docs/images/footing_band_*.png`); with F-bar `python demos/footing_band.py
# --patch cell --out results/footing_band_fbar --store docs/results/footing_band_fbar.json`
# (pictures `docs/images/footing_band_fbar_cell_*.png`).

# %%
"""A rigid strip footing punched into a softening clay with the gradient regularisation
(finite strain, moving points, a footing of particles, adaptive sub-steps)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx import problems  # noqa: E402
from gimpx.errors import ConvergenceError  # noqa: E402
from gimpx.gradient import GradientPlasticity  # noqa: E402
from gimpx.grid import BackgroundGrid  # noqa: E402
from gimpx.kinematics import BBar, FiniteStrain  # noqa: E402
from gimpx.materials import VonMises  # noqa: E402
from gimpx.points import MaterialPoints  # noqa: E402
from gimpx.scene import Loading, Scene  # noqa: E402
from gimpx.solver import Solver  # noqa: E402
from gimpx.terms import Dirichlet, ParticleDisplacement  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GRIDS = (8, 12, 16)  # cells per footing width B
B = 1.0
SOIL = {"E": 1000.0, "nu": 0.3, "sigma_y": 1.0, "H": -20.0, "residual_yield": 0.3}
C_U = SOIL["sigma_y"] / np.sqrt(3.0)
WIDTH = 0.4  # the gradient model's 1D zone width, in B
PENETRATION = 0.5  # the target, in B
POINTS_PER_CELL = 3
FOOTING = "footing"
#: penetration / B at the ends of the output steps: fine over the peak, then 0.02 B
STAGES = tuple(float(s) for s in np.round(np.concatenate(
    [[0.0025, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.04], np.arange(0.06, 0.5001, 0.02)]),
    6))
#: the perfectly plastic reference of each grid: the first output steps, to 0.02 B (past the
#: softening soil's peak)
REFERENCE_STAGES = STAGES[:6]
PICTURES = (0.04, 0.2, 0.5)  # penetrations / B of the pictures


def footing_band(cells_per_B: int, penetration: float = PENETRATION, stages=STAGES,
                 width: float = WIDTH, depth: float = 2.0, extent: float = 3.0,
                 headroom: float = 0.5, max_cuts: int = 8,
                 perfect: bool = False, patch: str | None = None) -> problems.Problem:
    """The punch of the demo on a grid of h = B / ``cells_per_B``.

    Args:
        cells_per_B: cells per footing width B (even: the footing's edge is a grid line).
        penetration: the footing's travel at load factor 1, in B.
        stages: penetrations / B of the output steps (<= ``penetration``).
        width: the gradient model's 1D zone width w, in B
            (:meth:`GradientPlasticity.from_band_width`).
        depth, extent, headroom: the soil's depth and width and the empty space above it,
            in B.
        max_cuts: halvings of a sub-step before the run stops.
        perfect: the reference of the same discretisation: the soil perfectly plastic
            (H = 0) and without the gradient effect, whose plateau is Prandtl's
            (2 + pi) c_u times the locking of the grid.
        patch: F-bar over this patch (``gimpx.BBar(patch=...)``: "group", "cell" or
            "nodal"), or None for none.

    Returns:
        The scene and ``{"B", "c_u", "penetration", "h", "width", "gradient"}`` (the
        penetration in length units; the gradient term, its c, and its modulus H_chi once
        the scene is validated; None when ``perfect``).
    """
    h = B / cells_per_B
    nx, ny, nup = round(extent * B / h), round(depth * B / h), round(headroom * B / h)
    lx, ly = nx * h, ny * h
    grid = BackgroundGrid.box([0.0, -ly], [lx, nup * h], [nx, ny + nup])
    points = MaterialPoints.seed(grid, POINTS_PER_CELL, 0.0, box=([0.0, -ly], [lx, 0.0]))
    if perfect:
        material = VonMises(SOIL["E"], SOIL["nu"], SOIL["sigma_y"])
    else:
        material = VonMises(SOIL["E"], SOIL["nu"], SOIL["sigma_y"], hardening=SOIL["H"],
                            residual_yield=SOIL["residual_yield"])
    s = penetration * B
    row = 0.5 * h / POINTS_PER_CELL
    footing = ParticleDisplacement([0, 1], value=[0.0, -s], face="+y", name=FOOTING,
                                   box=([0.0, -row], [0.5 * B, 0.0]))
    gradient = GradientPlasticity.from_band_width(width * B, SOIL["H"])
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(0, lx, "roller"),
               Dirichlet(1, -ly, "roller"), footing, FiniteStrain()]
    if not perfect:
        effects.append(gradient)
    if patch is not None:
        effects.append(BBar(patch=patch))
    factors = [float(p) / penetration for p in stages]
    scene = Scene(grid=grid, points=points, material=material, effects=effects,
                  scheme="ugimp", move_points=True, loading=Loading(factors_=factors),
                  name="footing_band")
    scene.solver.adaptive = True
    scene.solver.max_cuts = max_cuts
    scene.solver.line_search = 8
    return problems.Problem(scene, {"B": B, "c_u": C_U, "penetration": s, "h": h,
                                    "width": width * B,
                                    "gradient": None if perfect else gradient})


def run(cells_per_B: int, pictures=PICTURES, **kwargs) -> dict:
    """Run one grid to the end or the first failed step.

    Args:
        cells_per_B: B / h.
        pictures: penetrations / B at which the points are kept.
        kwargs: further arguments of :func:`footing_band`.

    Returns:
        ``cells_per_B``, ``h``, ``points``, the curve (``penetration_over_B``, ``q_over_cu``),
        ``substeps`` (Newton iterations of every sub-step), ``kuhn_tucker`` (the report of
        every output step), ``failure`` (None or its cause), ``time_s``, ``kappa_max``,
        ``heave_over_B`` (the highest point's height over B at the end) and ``kept`` (the
        penetration / B and a copy of the points at each of ``pictures``).
    """
    problem = footing_band(cells_per_B, **kwargs)
    scene, f = problem.scene, problem.parameters
    scene.validate()
    solver = Solver(scene)
    term = f["gradient"]
    rows: dict = {"cells_per_B": cells_per_B, "h": f["h"],
                  "c": None if term is None else term.c,
                  "modulus": None if term is None else float(term.modulus),
                  "points": int(solver.points.count),
                  "penetration_over_B": [0.0], "q_over_cu": [0.0], "substeps": [],
                  "kuhn_tucker": [], "failure": None, "kept": []}
    t0 = time.perf_counter()
    try:
        for k, factor in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(factor), k)
            pen = float(factor) * f["penetration"] / f["B"]
            q = -record.reactions[FOOTING][1] / (0.5 * f["B"]) / f["c_u"]
            rows["penetration_over_B"].append(pen)
            rows["q_over_cu"].append(float(q))
            rows["substeps"] += list(record.substeps)
            report = dict(record.terms.get("gradient_plasticity") or {})
            report.pop("passes", None)
            rows["kuhn_tucker"].append(report)
            if any(abs(pen - s) < 1e-9 for s in pictures):
                rows["kept"].append((pen, solver.points.copy()))
            print(f"  B/h = {cells_per_B}: penetration/B = {pen:.4f}, q/c_u = {q:.4f}, "
                  f"sub-steps {record.substeps}, {time.perf_counter() - t0:.0f} s",
                  flush=True)
    except ConvergenceError as exc:
        rows["failure"] = problems.failure_reason(exc)
        print(f"  B/h = {cells_per_B}: stopped: {rows['failure']}", flush=True)
    rows["time_s"] = time.perf_counter() - t0
    points = solver.points
    rows["kappa_max"] = float(points.state["eq_plastic_strain"].max())
    rows["heave_over_B"] = float(points.x[:, 1].max() / f["B"])  # the surface started at 0
    solver.close()
    return rows


def summarise(r: dict) -> dict:
    """The numbers of one run for the result file (no point arrays)."""
    q = np.array(r["q_over_cu"])
    pen = np.array(r["penetration_over_B"])
    peak = int(np.argmax(q))
    kt = [k for k in r["kuhn_tucker"] if k]
    return {
        "cells_per_B": r["cells_per_B"], "h": r["h"], "points": r["points"],
        "c": r["c"], "modulus": r["modulus"],
        "curve": {"penetration_over_B": pen.tolist(), "q_over_cu": q.tolist()},
        "peak_q_over_cu": float(q[peak]), "peak_at_penetration_over_B": float(pen[peak]),
        "peak_over_prandtl": float(q[peak] / problems.PRANDTL),
        "min_after_peak_q_over_cu": float(q[peak:].min()),
        "min_after_peak_at_penetration_over_B": float(pen[peak + int(np.argmin(q[peak:]))]),
        "residual_q_over_cu": float(q[-1]),
        "residual_over_peak": float(q[-1] / q[peak]) if q[peak] > 0 else None,
        "reached_penetration_over_B": float(pen[-1]),
        "failure": r["failure"],
        "substeps": len(r["substeps"]),
        "median_newton_iterations_per_substep": (float(np.median(r["substeps"]))
                                                 if r["substeps"] else None),
        "max_newton_iterations_per_substep": max(r["substeps"], default=None),
        "max_yield_elastic": max((k["max_yield_elastic"] for k in kt), default=None),
        "min_increment": min((k["min_increment"] for k in kt), default=None),
        "max_consistency": max((k["max_consistency"] for k in kt), default=None),
        "max_balance": max((k["balance"] for k in kt), default=None),
        "floored_points": int(max((k.get("floored_points", 0) for k in kt), default=0)),
        "kappa_max": r["kappa_max"],
        "heave_over_B": r["heave_over_B"],
        "time_s": r["time_s"],
    }


def reference(n: int, patch: str | None = None) -> dict:
    """The perfectly plastic soil on the same grid, kinematics and footing, without the
    gradient effect (:func:`footing_band` with ``perfect``), over :data:`REFERENCE_STAGES`:
    its q / c_u at the end over Prandtl's (2 + pi) is a lower bound of the locking factor of
    the discretisation (its curve still rises there: it has no plateau).

    Args:
        n: B / h.
        patch: F-bar's patch, or None.

    Returns:
        ``cells_per_B``, the curve, ``max_q_over_cu``, ``locking_factor``, ``failure``,
        ``time_s``.
    """
    r = run(n, pictures=(), stages=REFERENCE_STAGES, perfect=True,
            penetration=max(REFERENCE_STAGES), patch=patch)
    q = np.array(r["q_over_cu"])
    return {"cells_per_B": n, "curve": {"penetration_over_B": r["penetration_over_B"],
                                        "q_over_cu": q.tolist()},
            "max_q_over_cu": float(q.max()), "locking_factor": float(q.max() / problems.PRANDTL),
            "failure": r["failure"], "time_s": r["time_s"]}


def curve(runs: list[dict], path: Path, references: dict | None = None,
          title: str = "rigid rough footing, softening clay, gradient model (w = 0.4 B)"
          ) -> None:
    """The load-penetration curves of the runs, with Prandtl's (2 + pi) c_u and the
    perfectly plastic references (dotted)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for r in runs:
        line, = ax.plot(r["penetration_over_B"], r["q_over_cu"], "-",
                        label=f"h = B/{r['cells_per_B']}")
        ref = (references or {}).get(f"B_over_h_{r['cells_per_B']}")
        if ref is not None:
            ax.plot(ref["curve"]["penetration_over_B"], ref["curve"]["q_over_cu"], ":",
                    color=line.get_color(),
                    label=f"h = B/{r['cells_per_B']}, perfectly plastic, no gradient")
    ax.axhline(problems.PRANDTL, color="k", ls="--", lw=0.8,
               label="(2 + pi) c_u, perfectly plastic")
    ax.set_xlabel("penetration / B")
    ax.set_ylabel("q / c_u")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def pictures(r: dict, out: Path, prefix: str = "footing_band") -> list[str]:
    """The deformed particles coloured by kappa at the kept stages."""
    from gimpx.plot import plot_points

    names = []
    for pen, points in r["kept"]:
        name = f"{prefix}_{r['cells_per_B']}_{int(round(100 * pen)):02d}.png"
        plotter = plot_points(points, field="eq_plastic_strain", screenshot=out / name,
                              cmap="magma", window_size=(900, 640),
                              title=f"h = B/{r['cells_per_B']}, penetration {pen:.2f} B")
        plotter.close()
        names.append(name)
    return names


def main(grids=GRIDS, out: str | Path = "results/footing_band", screenshot: bool = True,
         images: Path | None = None, store: Path | None = None,
         patch: str | None = None) -> dict:
    out = problems.prepare(out)
    started = problems.provenance()
    runs = [run(n, patch=patch) for n in grids]
    references = {f"B_over_h_{n}": reference(n, patch) for n in grids}
    prefix = "footing_band" if patch is None else f"footing_band_fbar_{patch}"
    result = {"demo": "footing_band", "B": B, "soil": SOIL, "c_u": C_U,
              "gradient_width_over_B": WIDTH, "target_penetration_over_B": PENETRATION,
              "points_per_cell": POINTS_PER_CELL, "scheme": "ugimp", "fbar_patch": patch,
              "kinematics": ("finite strain (Hencky), moving points, no B-bar" if patch is None
                             else f"finite strain (Hencky), moving points, F-bar over {patch}"),
              "footing": "rough, particles at their upper faces",
              "prandtl": problems.PRANDTL,
              "kuhn_tucker_of": "the last sub-step of every output step",
              "grids": {f"B_over_h_{r['cells_per_B']}": summarise(r) for r in runs},
              "perfectly_plastic": references}
    for name, g in result["grids"].items():
        ref = references[name]["curve"]
        at_peak = float(np.interp(g["peak_at_penetration_over_B"], ref["penetration_over_B"],
                                  ref["q_over_cu"]))
        g["perfectly_plastic_at_peak_q_over_cu"] = at_peak
        g["peak_over_perfectly_plastic"] = g["peak_q_over_cu"] / at_peak
    for name, g in result["grids"].items():
        print(name, {k: v for k, v in g.items() if k != "curve"}, flush=True)
    title = "rigid rough footing, softening clay, gradient model (w = 0.4 B)"
    curve(runs, out / f"{prefix}_curve.png", references,
          title if patch is None else f"{title}, F-bar over {patch}")
    names = [f"{prefix}_curve.png"]
    if screenshot:
        for r in runs:
            names += pictures(r, out, prefix)
    path = problems.write_result(out, result, started)
    problems.publish(out, path, names, images, store)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grids", type=int, nargs="+", default=list(GRIDS),
                        help="cells per footing width B")
    parser.add_argument("--out", default="results/footing_band")
    parser.add_argument("--images", default=str(ROOT / "docs" / "images"),
                        help="where the pictures are copied ('' for nowhere)")
    parser.add_argument("--store", default=str(ROOT / "docs" / "results" / "footing_band.json"),
                        help="where result.json is copied ('' for nowhere)")
    parser.add_argument("--patch", default=None, choices=("group", "cell", "nodal"),
                        help="F-bar over this patch (default: no F-bar)")
    args = parser.parse_args()
    main(args.grids, args.out, images=Path(args.images) if args.images else None,
         store=Path(args.store) if args.store else None, patch=args.patch)
