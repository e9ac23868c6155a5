# %% [markdown]
# # Collapse of a vertical cut under increasing self-weight
#
# A vertical cut of height H in undrained clay (von Mises, perfect plasticity, plane strain,
# c_u = sigma_y / sqrt 3) stands on a rough rigid base (fixed on y = 0); the soil extends
# 2.5 H behind the face, with a roller on the far side x = 0; the face x = 2.5 H and the top
# y = H are free. Gravity grows with the load factor lambda: the scene's g is chosen so that
# lambda = 1 is gamma H / c_u = 5, beyond collapse. When lambda exceeds the collapse load
# Newton fails, the solver halves the step ``max_cuts`` = 6 times and raises
# ``gimpx.ConvergenceError``; we catch it and take the last converged load factor as the
# collapse estimate (a lower estimate of the discrete collapse load, to a sixty-fourth of
# the last step).
#
# **Classical values** of the stability number N = gamma H_c / c_u of a vertical cut in a
# Tresca soil: 2 (a vertical tension-free face, the simplest statically admissible field), a
# lower bound of 2 sqrt 2 = 2.83 (Heyman 1973), the plane-wedge upper bound 4, the rotating
# toe mechanism 3.83 (for phi = 0 the log-spiral is a circle: Taylor's stability number
# 0.261, and Chen 1975, Limit Analysis and Soil Plasticity), and finite-element limit
# analysis bounds that bracket the exact value at about 3.78 (Pastor, Thai & Francescato
# 2000, IJNAMG 24).
#
# **Model choices.** uGIMP with one point per cell (one-point quadrature of Q1, which does not
# lock, see the strip footing; 2x2 points per cell did not collapse up to gamma H / c_u = 5);
# the grid ends at the face and at the top surface: nodes beyond a free face get a support of
# the order of the face displacement, and with one point per cell Newton then stalled in the
# first step (docs/plasticity.md). The limit load of
# associated perfect plasticity does not depend on the elastic constants; E / c_u = 1e4 keeps
# the deformation before collapse small, and a run with E / c_u = 1e3 shows the geometric
# effect of the moving particles. With ``gimpx.FiniteStrain()`` in the effects the same
# problem runs in the updated-Lagrangian Hencky setting.
#
# The deformation at collapse stays small under load control (here below 1 % of H): a
# perfectly plastic mechanism has no equilibrium beyond the collapse load. Following the
# mechanism into large deformation needs path following: `demos/cut_flow.py` follows it
# with :class:`gimpx.IndirectControl` on a grid with empty cells in front of the face, at
# finite strain, to a crest settlement of 0.3 H (docs/empty_cells.md).

# %%
"""Vertical cut in undrained clay: collapse under growing gravity, gamma H / c_u ~ 3.8."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx.parallel import global_count  # noqa: E402
from gimpx.problems import (  # noqa: E402
    failure_reason,
    gathered,
    is_root,
    prepare,
    provenance,
    rank_sum,
    save_results,
    write_result,
)
from gimpx.solver import Solver  # noqa: E402

N_MAX = 5.0  # gamma H / c_u at load factor 1
UPPER_BOUND = 3.83  # Chen (1975), toe circle
EXACT_BRACKET = 3.78  # finite-element limit analysis, about (Pastor et al. 2000)


def schedule(n_coarse: float = 3.0, d_coarse: float = 0.5, d_fine: float = 0.02,
             n_end: float = N_MAX) -> list[float]:
    """Load factors: steps of d_coarse in gamma H / c_u up to n_coarse, then d_fine."""
    coarse = np.arange(d_coarse, n_coarse + 1e-9, d_coarse)
    fine = np.arange(n_coarse + d_fine, n_end + 1e-9, d_fine)
    return (np.concatenate([coarse, fine]) / N_MAX).tolist()


def build_scene(cells_per_height: int = 10, points_per_cell: int = 1, scheme: str = "ugimp",
                E: float = 1e4, nu: float = 0.3, c_u: float = 1.0, height: float = 1.0,
                back: float = 2.5, front_cells: int = 0, finite_strain: bool = False,
                factors=None) -> gimpx.Scene:
    """The cut: soil [0, back*H] x [0, H] on a grid that ends at the face, unless
    ``front_cells`` > 0 adds cells in front of it; gravity g = N_MAX c_u / (rho H), rho = 1."""
    h = height / cells_per_height
    nx = round(back * cells_per_height)
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [(nx + front_cells) * h, height],
                                    [nx + front_cells, cells_per_height])
    points = gimpx.MaterialPoints.seed(grid, points_per_cell, 1.0,
                                       box=([0.0, 0.0], [nx * h, height]))
    material = gimpx.VonMises(E, nu, np.sqrt(3.0) * c_u)
    effects = [gimpx.Gravity([0.0, -N_MAX * c_u / height]),
               gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "fixed")]
    if finite_strain:
        effects.append(gimpx.FiniteStrain())
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                        scheme=scheme,
                        loading=gimpx.Loading(factors_=factors if factors else schedule()),
                        name="slope_collapse")
    scene.cut = {"height": height, "c_u": c_u, "face": nx * h, "h": h}
    return scene



def run(scene: gimpx.Scene) -> tuple[Solver, dict]:
    """Load until Newton fails; the last converged gamma H / c_u is the collapse estimate
    (in parallel the maxima over the particles are on rank 0 only)."""
    # the crest point, by id (in parallel each rank keeps only its points after validate)
    crest = scene.points.ids[int(np.argmin(np.linalg.norm(
        scene.points.x0 - [scene.cut["face"], scene.cut["height"]], axis=1)))]
    scene.validate()
    solver = Solver(scene)
    comm = scene.grid.comm
    rows: dict = {"N": [0.0], "crest_settlement": [0.0], "failure": None}
    t0 = time.perf_counter()
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            solver.advance(float(lam), k)
            rows["N"].append(float(lam) * N_MAX)
            on_crest = solver.points.ids == crest  # on the rank that holds it
            rows["crest_settlement"].append(
                -float(rank_sum(comm, float(solver.points.displacement[on_crest, 1].sum()))))
    except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
        rows["failure"] = failure_reason(exc)
    rows["time"] = time.perf_counter() - t0
    rows["collapse"] = solver.load_factor * N_MAX
    p = gathered(solver)  # all the points on rank 0, None on the others
    if p is not None:
        rows["max_displacement"] = float(np.abs(p.displacement).max())
        rows["max_eq_plastic_strain"] = float(p.state["eq_plastic_strain"].max())
    rows["points"] = global_count(comm, solver.points)
    return solver, rows


def key_numbers(results: dict, cases: tuple) -> dict:
    """The numbers the documentation quotes (results/slope_collapse/result.json): per run the
    collapse estimate gamma H / c_u (the last converged load factor), its difference from 3.78
    and 3.83, the largest displacement over H, the largest plastic strain, why the next step
    failed and the run time."""
    out: dict = {"demo": "slope_collapse", "upper_bound_chen": UPPER_BOUND,
                 "exact_about": EXACT_BRACKET, "runs": {}}
    for label, n, E, finite in cases:
        r = results[label]
        out["runs"][label] = {
            "cells_per_H": n, "E_over_c_u": E, "finite_strain": finite,
            "collapse": r["collapse"],
            "vs_exact_about": r["collapse"] / EXACT_BRACKET - 1.0,
            "vs_upper_bound": r["collapse"] / UPPER_BOUND - 1.0,
            "max_displacement_over_H": r["max_displacement"],
            "max_eq_plastic_strain": r["max_eq_plastic_strain"],
            "failure": r["failure"], "points": r["points"], "time_s": r["time"]}
    return out


def magnified(points: gimpx.MaterialPoints, factor: float) -> gimpx.MaterialPoints:
    """A copy of the points drawn at x0 + factor * displacement (for a picture)."""
    out = points.copy()
    out.x = points.x0 + factor * points.displacement
    return out


def main(out: str | Path = "results/slope_collapse", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {"upper_bound_chen": UPPER_BOUND, "exact_about": EXACT_BRACKET}
    cases = (("small_n10", 10, 1e4, False), ("small_n20", 20, 1e4, False),
             ("finite_n20", 20, 1e4, True), ("finite_n20_E1e3", 20, 1e3, True))
    pictures = {}
    for label, n, E, finite in cases:
        scene = build_scene(n, E=E, finite_strain=finite)
        solver, rows = run(scene)
        if n == 20 and screenshot:
            pictures[label] = (gathered(solver), scene.grid)  # the points on rank 0
        if not is_root():
            continue
        results[label] = rows
        print(f"{label:16s} h = H/{n}: collapse gamma H / c_u = {rows['collapse']:.3f} "
              f"({100 * (rows['collapse'] / EXACT_BRACKET - 1):+.1f} % vs 3.78), max |u| = "
              f"{rows['max_displacement']:.3g} H, {rows['time']:.0f} s")
    if not is_root():
        return {}
    _curves(results, out / "collapse_curves.png")
    names = ["collapse_curves.png"]
    if screenshot:
        from gimpx.plot import plot_points

        for label in ("small_n20", "finite_n20_E1e3"):
            points, grid = pictures[label]
            # drawn so that the largest displacement shows as 0.15 H
            factor = float(max(1.0, np.floor(0.15 / results[label]["max_displacement"])))
            name = f"collapse_{label}.png"
            plotter = plot_points(magnified(points, factor), field="eq_plastic_strain",
                                  screenshot=out / name, cmap="magma",
                                  title=f"{label}: gamma H / c_u = "
                                        f"{results[label]['collapse']:.3f}, "
                                        f"displacement x {factor:g}",
                                  window_size=(1100, 600))
            plotter.close()
            names.append(name)
    save_results(out, "slope_collapse", results)
    write_result(out, key_numbers(results, cases), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, Path(images))
    return results


def _curves(results: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4.3))
    for label in ("small_n10", "small_n20", "finite_n20", "finite_n20_E1e3"):
        r = results[label]
        ax.plot(np.array(r["crest_settlement"][1:]), r["N"][1:], ".-", ms=3,
                label=f"{label}: {r['collapse']:.3f}")
    ax.axhline(UPPER_BOUND, color="k", lw=0.8)
    ax.axhline(EXACT_BRACKET, color="k", lw=0.8, ls="--")
    ax.text(2e-5, UPPER_BOUND + 0.03, "3.83 (toe circle, upper bound)", fontsize=8)
    ax.text(2e-5, EXACT_BRACKET - 0.12, "about 3.78 (FE limit analysis bounds)", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("crest settlement / H")
    ax.set_ylabel("gamma H / c_u")
    ax.set_title("vertical cut: load factor until Newton fails")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
