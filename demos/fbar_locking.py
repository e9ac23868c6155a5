# %% [markdown]
# # F-bar: no volumetric locking at finite strain
#
# With several points per cell, nearly incompressible deformation locks a Q1 grid: every
# point imposes its own volume constraint. At small strain the ``bbar`` effect averages the
# volumetric strain over each stencil group; with ``finite_strain`` the same effect averages
# det(dF) (F-bar, ``gimpx/kinematics/fbar.py``). Two measurements:
#
# 1. **A nearly incompressible cantilever at finite strain** (nu = 0.499, Hencky elasticity,
#    cpGIMP, slender beam L/t = 10, end load P = k EI'/L^2 with the plane-strain
#    EI' = E t^3 / (12 (1 - nu^2))): the tip deflection under refinement with 2 x 2 points
#    per cell without and with F-bar (over each of its patches), against the elastica of the
#    same load (one point per cell is no reference here: its hourglass modes invert points
#    in the second step).
# 2. **Prandtl's smooth strip footing** (von Mises, isochoric flow; h = B/8, 2 x 2 points
#    per cell, uGIMP, settlement 0.006 B in 30 steps): the limit load at finite strain with
#    F-bar (default options, the in-plane split, the step average, and the cell and nodal
#    patches, against the small-strain B-bar over the same patches)
#    against the small-strain B-bar run, and without either (locked).

# %%
"""F-bar against locking at finite strain: a nearly incompressible cantilever and the
smooth strip footing (results in docs/results/fbar_locking.json)."""

from __future__ import annotations

from pathlib import Path

import gimpx
from gimpx.problems import (
    PRANDTL,
    incompressible_cantilever,
    is_root,
    prepare,
    provenance,
    run_footing,
    say,
    strip_footing,
    write_result,
)

#: the footing runs: (B-bar / F-bar options or None, finite strain)
FOOTINGS = {
    "bbar_small": ({}, False),
    "bbar_small_cell_patch": ({"patch": "cell"}, False),
    "bbar_small_nodal_patch": ({"patch": "nodal"}, False),
    "fbar_finite": ({}, True),
    "fbar_finite_plane_split_step_average": ({"fbar_split": "plane", "fbar_average": "step"},
                                             True),
    "fbar_finite_step_average": ({"fbar_average": "step"}, True),
    "fbar_finite_cell_patch": ({"patch": "cell"}, True),
    "fbar_finite_cell_patch_step_average": ({"patch": "cell", "fbar_average": "step"},
                                            True),
    "fbar_finite_nodal_patch": ({"patch": "nodal"}, True),
    "plain_finite": (None, True),
    "plain_small": (None, False),
}


#: the F-bar patches of the cantilever runs (the default total average)
CANTILEVER_PATCHES = ("group", "cell", "nodal")


def footing(kind: str, steps: int = 30) -> dict:
    """The peak q / c_u of the smooth footing, h = B/8, 2 x 2 points per cell, uGIMP."""
    problem = strip_footing(4, 2, steps=steps)
    options, finite = FOOTINGS[kind]
    if options is not None:
        problem.scene.effects.append(gimpx.BBar(**options))
    if finite:
        problem.scene.effects.append(gimpx.FiniteStrain())
    _, rows = run_footing(problem)
    return {"kind": kind, "peak_q_over_c_u": rows["peak"], "error_vs_prandtl": rows["error"],
            "q": rows["q"], "settlement_over_B": rows["settlement"],
            "iterations": rows["iterations"], "failure": rows["failure"],
            "time_s": rows["time"]}


def main(out: str | Path = "results/fbar_locking", grids=(2, 4, 8)) -> dict:
    out = prepare(out)
    started = provenance()
    result: dict = {"demo": "fbar_locking", "nu_cantilever": 0.499, "prandtl": PRANDTL,
                    "cantilever": [], "footing": {}}
    for n in grids:
        for fbar, patch in ((False, None),) + tuple((True, a) for a in CANTILEVER_PATCHES):
            row = incompressible_cantilever(n, 2, fbar, patch=patch or "group")
            row["patch"] = patch
            result["cantilever"].append(row)
            say(f"cantilever t/h = {n}, 2x2{f' F-bar ({patch})' if fbar else ''}: tip "
                f"{row['dv']:.4f} (elastica {row['dv_elastica']:.4f}), {row['time_s']:.1f} s")
    for kind in FOOTINGS:
        row = footing(kind)
        result["footing"][kind] = row
        say(f"footing {kind}: peak q = {row['peak_q_over_c_u']:.4f} c_u "
            f"({100 * row['error_vs_prandtl']:+.2f} % vs Prandtl), {row['time_s']:.1f} s")
    f = result["footing"]
    result["footing_peak_vs_bbar_small"] = {
        kind: f[kind]["peak_q_over_c_u"] / f["bbar_small"]["peak_q_over_c_u"] - 1.0
        for kind in FOOTINGS}
    # F-bar against the small-strain B-bar over the same patch
    result["footing_fbar_vs_bbar_same_patch"] = {
        patch: f[f"fbar_finite_{patch}_patch"]["peak_q_over_c_u"]
        / f[f"bbar_small_{patch}_patch"]["peak_q_over_c_u"] - 1.0 for patch in ("cell", "nodal")}
    result["footing_fbar_vs_bbar_same_patch"]["group"] = (
        f["fbar_finite"]["peak_q_over_c_u"] / f["bbar_small"]["peak_q_over_c_u"] - 1.0)
    if is_root():
        write_result(out, result, started)
    return result


if __name__ == "__main__":
    main()
