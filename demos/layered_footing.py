# %% [markdown]
# # A stiff footing body pushed into two-layer clay
#
# Several materials in one scene: a stiff elastic strip footing, made of particles of its
# own material, pushed into ground of two clay layers (Tresca: von Mises with
# sigma_y = sqrt(3) c_u, weightless, E = 1e4, nu = 0.3). Plane strain, half of the footing
# by symmetry (a roller on x = 0): footing width B = 1, the soil 3 B wide and 2 B deep, the
# upper layer H1 = 0.5 B thick; the footing body B/2 x 0.25 B (E = 1e7, nu = 0.3) sits on
# the surface with empty cells beside and above it. The body's top row of particles carries
# a `gimpx.ParticleDisplacement` (u_x = 0, u_y = -delta at their upper faces); the body is
# tied to the soil by the grid (a rough interface). Small strain with B-bar, moving points,
# cpGIMP, 2 x 2 points per cell, h = B/16, to a penetration of 0.06 B in 60 steps.
#
# **Cases.** The same scene with three pairs of strengths (upper c_u1 / lower c_u2): uniform
# (1 / 1), strong over soft (2 / 1) and soft over strong (1 / 2).
#
# **References.** Uniform: Prandtl's (2 + pi) c_u, which this grid's discretisation exceeds
# by its error (the rigid footing of particles on h = B/8 gave +17 %, docs/demos.md); the
# uniform case measures it on this grid. Strong over soft: the punching-shear estimate of
# Meyerhof & Hanna (1978, Can. Geotech. J. 15), the soft layer's Prandtl load plus the
# upper layer's shear on two vertical planes under the footing's edges,
# q = (2 + pi) c_u2 + 2 c_u1 H1 / B (a semi-empirical estimate: numerical limit analysis
# differs from it by up to 20 % for some geometries, Merifield, Sloan & Yu 1999,
# Geotechnique 49), bounded by the upper layer's own (2 + pi) c_u1. Soft over strong: the
# strong base confines the mechanism, so q exceeds the soft layer's (2 + pi) c_u1.
#
# **What is measured.** q / c_u1 (the body's reaction over the half-width B/2) against the
# penetration; the largest q, q at 0.06 B; each case's q over the uniform case's (which
# removes most of the discretisation error) against the reference ratios; pictures of the
# deformed particles coloured by the equivalent plastic strain.
#
# Run: `python demos/layered_footing.py` (writes `results/layered_footing/result.json`,
# copied to `docs/results/layered_footing.json`, and `docs/images/layered_footing_*.png`).
#
# **Deep penetration.** With Hencky finite strain, F-bar averaged over the grid cells and the
# line search the same scene goes on to half a footing width (docs/materials.md 7):
# `python demos/layered_footing.py --finite-strain --patch cell --line-search 4
# --cells-per-B 8 --penetration 0.5 --steps 500 --name layered_footing_deep
# --out results/layered_footing_deep --store docs/results/layered_footing_deep.json`.

# %%
"""A stiff footing body of particles pushed into two-layer clay (three materials in one
scene)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx import problems  # noqa: E402
from gimpx.errors import ConvergenceError, GimpxError  # noqa: E402
from gimpx.grid import BackgroundGrid  # noqa: E402
from gimpx.kinematics import BBar, FiniteStrain  # noqa: E402
from gimpx.materials import LinearElastic, VonMises  # noqa: E402
from gimpx.materials.dispatch import MaterialSet  # noqa: E402
from gimpx.points import MaterialPoints  # noqa: E402
from gimpx.scene import Loading, Scene  # noqa: E402
from gimpx.solver import Solver  # noqa: E402
from gimpx.terms import Dirichlet, ParticleDisplacement  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
B = 1.0
H1 = 0.5  # the upper layer's thickness, in B
SOIL_E, SOIL_NU = 1e4, 0.3
FOOTING_E, FOOTING_NU = 1e7, 0.3
FOOTING_HEIGHT = 0.25  # the body's height, in B
CELLS_PER_B = 16
POINTS_PER_CELL = 2
PENETRATION = 0.06  # in B
STEPS = 60
FOOTING = "footing"
#: upper c_u1, lower c_u2
CASES = {"uniform": (1.0, 1.0), "strong_over_soft": (2.0, 1.0),
         "soft_over_strong": (1.0, 2.0)}


def layered_footing(c_upper: float, c_lower: float, cells_per_B: int = CELLS_PER_B,
                    penetration: float = PENETRATION, steps: int = STEPS,
                    depth: float = 2.0, extent: float = 3.0,
                    headroom: float = 0.5, finite_strain: bool = False,
                    patch: str = "group", line_search: int = 0) -> problems.Problem:
    """The scene: two clay layers and a stiff footing body, three materials.

    Args:
        c_upper, c_lower: the undrained strengths c_u of the upper and lower layers.
        cells_per_B: B / h (a multiple of 4: the layer boundary, the body's height and its
            edge on grid lines).
        penetration: the body's travel at load factor 1, in B.
        steps: load steps.
        depth, extent: the soil's depth and width, in B.
        headroom: the grid above the surface, in B (the body and the heave).
        finite_strain: Hencky finite strain (B-bar then selects F-bar).
        patch: over what B-bar / F-bar average (``gimpx.BBar(patch=)``): "group", or
            "cell" for averages continuous as points cross grid lines (deep penetration).
        line_search: halvings of a Newton correction (the solver's ``line_search``).

    Returns:
        The scene and ``{"B", "c_upper", "c_lower", "penetration", "h"}`` (the penetration
        in length units).
    """
    h = B / cells_per_B
    nx, ny, nup = round(extent * B / h), round(depth * B / h), round(headroom * B / h)
    lx, ly = nx * h, ny * h
    grid = BackgroundGrid.box([0.0, -ly], [lx, nup * h], [nx, ny + nup])
    soil = MaterialPoints.seed(grid, POINTS_PER_CELL, 0.0, box=([0.0, -ly], [lx, 0.0]))
    body = MaterialPoints.seed(grid, POINTS_PER_CELL, 0.0,
                               box=([0.0, 0.0], [0.5 * B, FOOTING_HEIGHT * B]))
    points = MaterialPoints.concatenate([soil, body])
    upper = points.x[:, 1] > -H1 * B
    points.material = np.where(np.arange(points.count) >= soil.count, 2,
                               np.where(upper, 0, 1)).astype(np.int64)
    materials = MaterialSet({
        "upper": VonMises(SOIL_E, SOIL_NU, np.sqrt(3.0) * c_upper),
        "lower": VonMises(SOIL_E, SOIL_NU, np.sqrt(3.0) * c_lower),
        "footing": LinearElastic(FOOTING_E, FOOTING_NU)})
    s = penetration * B
    row = 0.5 * h / POINTS_PER_CELL
    top = FOOTING_HEIGHT * B
    footing = ParticleDisplacement([0, 1], value=[0.0, -s], face="+y", name=FOOTING,
                                   box=([0.0, top - row], [0.5 * B, top]))
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(0, lx, "roller"),
               Dirichlet(1, -ly, "roller"), footing, BBar(patch=patch)]
    if finite_strain:
        effects.append(FiniteStrain())
    scene = Scene(grid=grid, points=points, material=materials, effects=effects,
                  scheme="cpgimp", move_points=True, loading=Loading(steps=steps),
                  name="layered_footing")
    scene.solver.line_search = line_search
    return problems.Problem(scene, {"B": B, "c_upper": c_upper, "c_lower": c_lower,
                                    "penetration": s, "h": h})


def references(c_upper: float, c_lower: float) -> dict:
    """The reference loads of a case, in units of c_u1 (module docstring).

    Returns:
        ``prandtl_upper`` ((2 + pi) c_u1 / c_u1), ``punching`` (strong over soft: the
        punching-shear estimate capped by the upper layer's Prandtl load; else None).
    """
    punching = None
    if c_upper > c_lower:
        punching = min(problems.PRANDTL * c_lower + 2.0 * c_upper * H1,
                       problems.PRANDTL * c_upper) / c_upper
    return {"prandtl_upper": problems.PRANDTL, "punching": punching}


def run(case: str, keep: bool = True, **kwargs) -> dict:
    """Run one case to the end or the first failed step.

    Args:
        case: a key of :data:`CASES`.
        keep: keep a copy of the points at the end (for the picture).
        kwargs: further arguments of :func:`layered_footing`.

    Returns:
        ``case``, ``c_upper``, ``c_lower``, ``points``, the curve (``penetration_over_B``,
        ``q_over_cu1``), ``iterations`` per step, ``failure`` (None or its cause),
        ``time_s`` and, with ``keep``, ``kept`` (the points at the end).
    """
    c_upper, c_lower = CASES[case]
    problem = layered_footing(c_upper, c_lower, **kwargs)
    scene, f = problem.scene, problem.parameters
    scene.validate()
    solver = Solver(scene)
    rows: dict = {"case": case, "c_upper": c_upper, "c_lower": c_lower,
                  "points": int(solver.points.count), "penetration_over_B": [0.0],
                  "q_over_cu1": [0.0], "iterations": [], "failure": None}
    t0 = time.perf_counter()
    try:
        for k, factor in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(factor), k)
            rows["penetration_over_B"].append(float(factor) * f["penetration"] / f["B"])
            q = -record.reactions[FOOTING][1] / (0.5 * f["B"]) / c_upper
            rows["q_over_cu1"].append(float(q))
            rows["iterations"].append(record.iterations)
    except (ConvergenceError, GimpxError) as exc:  # (GimpxError: a point left the grid)
        rows["failure"] = problems.failure_reason(exc)
        print(f"  {case}: stopped: {rows['failure']}", flush=True)
    rows["time_s"] = time.perf_counter() - t0
    if keep:
        rows["kept"] = solver.points.copy()
    solver.close()
    return rows


def summarise(r: dict, uniform: dict | None) -> dict:
    """The numbers of one run for the result file (no point arrays).

    Args:
        r: the run (:func:`run`).
        uniform: the uniform case's summary (None for the uniform case itself).

    Returns:
        The curve, the largest q / c_u1 and q / c_u1 at the end, the references and, for a
        layered case, its q over the uniform case's (at the end, with c_u1 = 1 in both)
        against the reference over Prandtl's.
    """
    q = np.array(r["q_over_cu1"])
    ref = references(r["c_upper"], r["c_lower"])
    out = {"c_upper": r["c_upper"], "c_lower": r["c_lower"], "points": r["points"],
           "curve": {"penetration_over_B": r["penetration_over_B"], "q_over_cu1": q.tolist()},
           "max_q_over_cu1": float(q.max()), "end_q_over_cu1": float(q[-1]),
           "reached_penetration_over_B": float(r["penetration_over_B"][-1]),
           "failure": r["failure"], "references": ref,
           "newton_iterations_median": (float(np.median(r["iterations"]))
                                        if r["iterations"] else None),
           "time_s": r["time_s"]}
    if uniform is not None:
        # the uniform case's q over Prandtl's is the discretisation's factor at this grid
        factor = uniform["end_q_over_cu1"] / problems.PRANDTL
        out["end_q_over_uniform"] = float(q[-1] * r["c_upper"]
                                          / (uniform["end_q_over_cu1"] * uniform["c_upper"]))
        out["corrected_end_q_over_cu1"] = float(q[-1] / factor)
        if ref["punching"] is not None:
            out["corrected_over_punching"] = float(q[-1] / factor / ref["punching"])
    else:
        out["end_over_prandtl"] = float(q[-1] / problems.PRANDTL)
    return out


def curve(runs: list[dict], path: Path, cells_per_B: int = CELLS_PER_B) -> None:
    """q / c_u1 against the penetration for every case, with the references."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for r in runs:
        line, = ax.plot(r["penetration_over_B"], r["q_over_cu1"], "-",
                        label=f"{r['case'].replace('_', ' ')} (c_u1 / c_u2 = "
                              f"{r['c_upper']:g} / {r['c_lower']:g})")
        ref = references(r["c_upper"], r["c_lower"])["punching"]
        if ref is not None:
            ax.axhline(ref, color=line.get_color(), ls=":", lw=0.9,
                       label="punching estimate (Meyerhof & Hanna 1978)")
    ax.axhline(problems.PRANDTL, color="k", ls="--", lw=0.8, label="(2 + pi), uniform")
    ax.set_xlabel("penetration / B")
    ax.set_ylabel("q / c_u1 (upper layer)")
    ax.set_title(f"stiff footing body on two-layer clay, H1 = {H1:g} B, h = B/{cells_per_B}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def picture(r: dict, out: Path, name: str = "layered_footing") -> str:
    """The deformed particles at the end coloured by the equivalent plastic strain, the
    footing body in white (its strain is elastic)."""
    from gimpx.plot import plot_points

    name = f"{name}_{r['case']}.png"
    points = r["kept"]
    plotter = plot_points(points, field="eq_plastic_strain", screenshot=out / name,
                          cmap="magma", window_size=(900, 640),
                          title=f"{r['case'].replace('_', ' ')}: c_u1 / c_u2 = "
                                f"{r['c_upper']:g} / {r['c_lower']:g}, "
                                f"{r['penetration_over_B'][-1]:.2f} B")
    plotter.close()
    return name


def main(cases=tuple(CASES), out: str | Path = "results/layered_footing",
         screenshot: bool = True, images: Path | None = None,
         store: Path | None = None, name: str = "layered_footing",
         cells_per_B: int = CELLS_PER_B, penetration: float = PENETRATION,
         steps: int = STEPS, finite_strain: bool = False, patch: str = "group",
         line_search: int = 0) -> dict:
    """Run ``cases``; write result.json, the curve and the pictures (``name``_*.png).

    Args:
        cases, out, screenshot, images, store: what runs and where its files go.
        name: the prefix of the pictures' names.
        cells_per_B, penetration, steps, finite_strain, patch, line_search: as
            :func:`layered_footing`.

    Returns:
        The result (as written).
    """
    out = problems.prepare(out)
    started = problems.provenance()
    options = {"cells_per_B": cells_per_B, "penetration": penetration, "steps": steps,
               "finite_strain": finite_strain, "patch": patch, "line_search": line_search}
    runs = [run(case, keep=screenshot, **options) for case in cases]
    summaries: dict = {}
    uniform = None
    for r in sorted(runs, key=lambda r: r["case"] != "uniform"):
        summaries[r["case"]] = summarise(r, uniform)
        if r["case"] == "uniform":
            uniform = summaries["uniform"]
    result = {"demo": "layered_footing", "B": B, "upper_layer_thickness_over_B": H1,
              "soil": {"E": SOIL_E, "nu": SOIL_NU},
              "footing": {"E": FOOTING_E, "nu": FOOTING_NU, "height_over_B": FOOTING_HEIGHT,
                          "load": "u_x = 0, u_y on the top row's upper faces"},
              "cells_per_B": cells_per_B, "points_per_cell": POINTS_PER_CELL,
              "scheme": "cpgimp", "steps": steps, "patch": patch, "line_search": line_search,
              "kinematics": ("Hencky finite strain, F-bar" if finite_strain
                             else "small strain, B-bar") + ", moving points",
              "prandtl": problems.PRANDTL, "cases": summaries}
    for case, s in summaries.items():
        print(case, {k: v for k, v in s.items() if k != "curve"}, flush=True)
    curve(runs, out / f"{name}_curve.png", cells_per_B)
    names = [f"{name}_curve.png"]
    if screenshot:
        names += [picture(r, out, name) for r in runs]
    path = problems.write_result(out, result, started)
    problems.publish(out, path, names, images, store)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--out", default="results/layered_footing")
    parser.add_argument("--images", default=str(ROOT / "docs" / "images"),
                        help="where the pictures are copied ('' for nowhere)")
    parser.add_argument("--store",
                        default=str(ROOT / "docs" / "results" / "layered_footing.json"),
                        help="where result.json is copied ('' for nowhere)")
    parser.add_argument("--name", default="layered_footing",
                        help="the prefix of the pictures' names")
    parser.add_argument("--cells-per-B", type=int, default=CELLS_PER_B)
    parser.add_argument("--penetration", type=float, default=PENETRATION, help="in B")
    parser.add_argument("--steps", type=int, default=STEPS)
    parser.add_argument("--finite-strain", action="store_true",
                        help="Hencky finite strain (F-bar in place of B-bar)")
    parser.add_argument("--patch", default="group", choices=["group", "cell", "nodal"],
                        help="over what B-bar / F-bar average")
    parser.add_argument("--line-search", type=int, default=0,
                        help="halvings of a Newton correction (solver line_search)")
    args = parser.parse_args()
    main(args.cases, args.out, images=Path(args.images) if args.images else None,
         store=Path(args.store) if args.store else None, name=args.name,
         cells_per_B=args.cells_per_B, penetration=args.penetration, steps=args.steps,
         finite_strain=args.finite_strain, patch=args.patch, line_search=args.line_search)
