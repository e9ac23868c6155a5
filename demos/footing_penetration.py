# %% [markdown]
# # A rigid strip footing of particles pushed into a Tresca soil
#
# The problem of `demos/strip_footing.py` (weightless von Mises soil, c_u = 1, E / c_u = 1e4,
# half of a footing of width B = 2 on a block 3 B wide and 2.5 B deep), loaded not by a
# displacement on the grid plane y = 0, which the material leaves after a fraction of a cell,
# but by a rigid footing made of the soil's own top particles under the half-footing: a
# `gimpx.ParticleDisplacement` on them, which follows them down. The footing is rough (u_x = 0
# prescribed too, so that it keeps its width B; for a Tresca soil the rough and smooth footings
# have the same limit (2 + pi) c_u) or smooth (u_y only: its particles may spread, and the
# loaded width grows with them). The grid reaches 0.75 B above the surface for the heave;
# 2 x 2 points per cell, cpGIMP domains, moving points. Kinematics: incremental small strain
# with B-bar (the default), or Hencky finite strain with F-bar (`--finite-strain`), its
# finite-strain counterpart (`gimpx.kinematics.fbar`). The target is a penetration of one
# footing width B; the result records how far each run gets, the curve q / c_u against the
# penetration / B and the cause of a stop.
#
# Why a plain Newton stops near a penetration of one cell (h = B/8: at 0.112 B). B-bar and
# F-bar average the volumetric deformation over stencil groups (the points whose stencils
# start at the same node). A point enters another group when its domain crosses a grid line;
# the averages of both groups then jump (B-bar: the mean gradients that carry the pressure
# force; F-bar: det(F_bar), the pressure itself). Beside the footing's edge neighbouring
# points differ in mean stress by some 10 c_u, and such a crossing puts the converged state
# 25-30 % out of balance before any increment (`gimpx.Solver.start_imbalance`): no cut of the
# step removes it, and full Newton steps from there diverge through the nodes of the row
# above the footing, which keep a sliver of support (a singular LU pivot at small strain, an
# inverted point at finite strain). The solver's line search (`--line-search 4`) does not
# carry it past: with F-bar at h = B/6 and B/8 the rough and smooth runs stop between 0.11
# and 0.12 B (Newton stalls near a relative residual of 1, or points invert), stored in
# `docs/results/footing_penetration_fbar.json`.
#
# Averages that do not jump (`--patch cell`, `gimpx.BBar(patch="cell")`): F-bar's average
# projected onto the grid cells with the fractions of the points' domains in them, which
# are continuous in the positions. The footing then goes on towards one width on a plateau
# of q: with 2 x 2 points and cpGIMP the rough footing reaches 1 B on h = B/4 and the smooth
# one on h = B/8, the rough one on h = B/8 stops at 0.44 B on the next step's stencils (its
# points stretched along the footing's side); with 3 x 3 points and uGIMP the rough footing
# reaches 1 B on h = B/8 and 0.979 B on h = B/12, where a point at the block's bottom corner
# leaves the grid, and 1 B on h = B/12 in a block 3.5 B deep (`--depth 3.5`; docs/demos.md
# has the numbers).
#
# Run: `python demos/footing_penetration.py` (B-bar, small strain, h = B/8, 250 steps,
# `docs/results/footing_penetration.json`); `python demos/footing_penetration.py
# --finite-strain --line-search 4 --grids 3 4 --steps 100 --cases rough smooth --out
# results/footing_penetration_fbar` (F-bar over the stencil groups,
# `docs/results/footing_penetration_fbar.json`); `python demos/footing_penetration.py
# --finite-strain --patch cell --line-search 4 --grids 2 4 --cases rough smooth --name
# footing_penetration_cell --out results/footing_penetration_cell` (over the cells,
# `docs/results/footing_penetration_cell.json`) and the same with `--scheme ugimp
# --points-per-cell 3 --grids 4 --name footing_penetration_cell_3x3 --out
# results/footing_penetration_cell_3x3` (`docs/results/footing_penetration_cell_3x3.json`).

# %%
"""A rigid strip footing of particles pushed towards a penetration of one footing width."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    PRANDTL,
    is_root,
    penetrating_footing,
    prepare,
    provenance,
    run_penetrating_footing,
    write_result,
)

ROOT = Path(__file__).resolve().parents[1]


# %%
def main(out: str | Path = "results/footing_penetration", screenshot: bool = True,
         images: str | Path | None = None, steps: int = 250, grids=(4,),
         cases=("rough", "smooth"), finite_strain: bool = False, line_search: int = 0,
         predictor: str = "zero", patch: str = "group", scheme: str = "cpgimp",
         points_per_cell: int = 2, name: str | None = None, depth: float = 2.5) -> dict:
    out = prepare(out)
    started = provenance()
    if name is None:
        name = "footing_penetration_fbar" if finite_strain else "footing_penetration"
    kinematics = (f"Hencky finite strain, moving points, F-bar (over {patch})"
                  if finite_strain else "small strain, moving points, B-bar")
    result: dict = {"demo": "footing_penetration", "prandtl": PRANDTL, "steps": steps,
                    "target_penetration_over_B": 1.0, "points_per_cell": points_per_cell,
                    "depth_over_B": depth,
                    "scheme": scheme, "penalty_at": "centres", "kinematics": kinematics,
                    "line_search": line_search, "predictor": predictor, "runs": {}}
    if finite_strain:
        result["patch"] = patch
    if tuple(grids) == (4,):
        result["cells_per_half_width"] = 4
    curves, ends = {}, {}
    for cells in grids:
        for case in cases:
            problem = penetrating_footing(cells, steps=steps, rough=case == "rough",
                                          finite_strain=finite_strain,
                                          line_search=line_search, predictor=predictor,
                                          patch=patch, scheme=scheme,
                                          points_per_cell=points_per_cell, depth=depth)
            solver, rows = run_penetrating_footing(problem)
            label = f"{case}_{cells}"
            curves[label] = (np.array(rows["penetration"]), np.array(rows["q"]))
            ends[label] = _state(solver)
            result["runs"][label] = summary(rows, cells, case)
            print(label, {k: v for k, v in result["runs"][label].items() if k != "curve"},
                  flush=True)
    if not finite_strain and tuple(grids) == (4,):  # the layout of the first stored result
        result["cases"] = {k.rsplit("_", 1)[0]: v for k, v in result.pop("runs").items()}
    if is_root():
        figure = out / f"{name}.png"
        _figure(curves, ends, figure, kinematics)
        write_result(out, result, started)
        if images is not None:
            Path(images).mkdir(parents=True, exist_ok=True)
            shutil.copy(figure, Path(images))
    return result


def summary(rows: dict, cells: int, case: str) -> dict:
    """The numbers of one run: how far it got, q / c_u at the start, its range, its plateau
    (the mean and spread over the second half of the penetration reached), the cause of a
    stop, Newton iterations and time."""
    q, pen = np.array(rows["q"]), np.array(rows["penetration"])
    out = {"cells_per_half_width": cells, "case": case,
           "reached_penetration_over_B": float(pen[-1]), "failure": rows["failure"],
           "failure_message": rows["failure_message"]}
    if q.size > 1:
        late = pen >= 0.5 * pen[-1]
        late[0] = False
        out.update({
            "q_over_cu_first_step": float(q[1]),
            "q_over_cu_min": float(q[1:].min()),
            "q_over_cu_max": float(q[1:].max()),
            "q_over_prandtl_max": float(q[1:].max() / PRANDTL),
            "q_over_cu_second_half_mean": float(q[late].mean()),
            "q_over_cu_second_half_min": float(q[late].min()),
            "q_over_cu_second_half_max": float(q[late].max()),
        })
    out.update({"newton_iterations_median": float(np.median(rows["iterations"])),
                "newton_iterations_total": int(np.sum(rows["iterations"])),
                "cuts_total": int(np.sum(rows["cuts"])), "time_s": rows["time"],
                "curve": {"penetration_over_B": pen.tolist(), "q_over_cu": q.tolist()}})
    return out


def _state(solver) -> dict:
    """The particles at the end of a run: positions and plastic strain (serial)."""
    p = solver.points
    return {"x": p.x.copy(), "eps_p": np.asarray(p.state.get("eq_plastic_strain",
                                                             np.zeros(p.count))).copy()}


# %%
def _figure(curves: dict, ends: dict, path: Path, kinematics: str) -> None:
    n = len(ends)
    fig, axes = plt.subplots(1, 1 + n, figsize=(5.5 + 4.5 * n, 4),
                             gridspec_kw={"width_ratios": [1.2] + [1.0] * n})
    ax = axes[0]
    for label, (pen, q) in curves.items():
        case, cells = label.rsplit("_", 1)
        ax.plot(pen, q, "-", label=f"{case}, h = B/{2 * int(cells)}")
    ax.axhline(PRANDTL, color="k", ls="--", label="(2 + pi) c_u")
    ax.set_xlabel("penetration / B")
    ax.set_ylabel("q / c_u")
    ax.set_ylim(0.0, 1.6 * PRANDTL)
    ax.set_title(kinematics, fontsize=9)
    ax.legend(fontsize=8)
    for ax, (label, state) in zip(axes[1:], ends.items(), strict=True):
        x, e = state["x"], state["eps_p"]
        near = (x[:, 0] < 3.0) & (x[:, 1] > -3.0)
        sc = ax.scatter(x[near, 0], x[near, 1], c=e[near], s=4, cmap="viridis",
                        vmin=0.0, vmax=max(float(np.percentile(e[near], 99)), 1e-12))
        ax.set_aspect("equal")
        case, cells = label.rsplit("_", 1)
        ax.set_title(f"{case}, h = B/{2 * int(cells)}: end of the run", fontsize=9)
        fig.colorbar(sc, ax=ax, shrink=0.8, label="equivalent plastic strain")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--finite-strain", action="store_true",
                        help="Hencky finite strain with F-bar instead of B-bar small strain")
    parser.add_argument("--line-search", type=int, default=0,
                        help="halvings of a Newton correction (solver line_search)")
    parser.add_argument("--predictor", default="zero", choices=("zero", "secant"))
    parser.add_argument("--patch", default="group", choices=("group", "cell", "nodal"),
                        help="what F-bar averages over, with --finite-strain (gimpx.BBar)")
    parser.add_argument("--scheme", default="cpgimp", choices=("ugimp", "cpgimp"))
    parser.add_argument("--points-per-cell", type=int, default=2)
    parser.add_argument("--depth", type=float, default=2.5, help="the soil's depth / B")
    parser.add_argument("--name", default=None,
                        help="the result's name (default footing_penetration[_fbar])")
    parser.add_argument("--grids", type=int, nargs="*", default=[4],
                        help="cells under the half-footing (h = B / (2 cells))")
    parser.add_argument("--steps", type=int, default=250)
    parser.add_argument("--cases", nargs="*", default=["rough", "smooth"],
                        choices=("rough", "smooth"))
    parser.add_argument("--out", default="results/footing_penetration")
    args = parser.parse_args()
    main(args.out, images=ROOT / "docs" / "images", steps=args.steps, grids=args.grids,
         cases=args.cases, finite_strain=args.finite_strain, line_search=args.line_search,
         predictor=args.predictor, patch=args.patch, scheme=args.scheme,
         points_per_cell=args.points_per_cell, name=args.name, depth=args.depth)
