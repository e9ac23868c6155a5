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
#    per cell without and with F-bar, against the elastica of the same load (one point per
#    cell is no reference here: its hourglass modes invert points in the second step).
# 2. **Prandtl's smooth strip footing** (von Mises, isochoric flow; h = B/8, 2 x 2 points
#    per cell, uGIMP, settlement 0.006 B in 30 steps): the limit load at finite strain with
#    F-bar (default options, and the in-plane split and the step average) against the
#    small-strain B-bar run, and without either (locked).

# %%
"""F-bar against locking at finite strain: a nearly incompressible cantilever and the
smooth strip footing (results in docs/results/fbar_locking.json)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import gimpx
from gimpx.analytical import elastica_tip
from gimpx.problems import (
    PRANDTL,
    cantilever_scene,
    is_root,
    prepare,
    provenance,
    run_footing,
    say,
    strip_footing,
    write_result,
)

NU = 0.499


def cantilever(cells_through: int, ppc: int, fbar: bool, k: float = 1.0,
               steps: int = 4) -> dict:
    """Tip deflection / X* of the nearly incompressible cantilever (see the header)."""
    problem = cantilever_scene(cells_through, ppc, "cpgimp", steps=steps, k_max=k)
    scene, info = problem.scene, problem.parameters
    E = 1.0e5
    scene.material = gimpx.LinearElastic(E, NU)
    # the load of k for the plane-strain bending stiffness E' = E / (1 - nu^2)
    load = next(e for e in scene.effects if isinstance(e, gimpx.PointLoad))
    load.force = load.force / (1.0 - NU**2)
    if fbar:
        scene.effects.append(gimpx.BBar())
    t0 = time.perf_counter()
    scene.run()
    p = scene.points
    loaded = np.isin(p.ids, info["ids"])
    tip = (p.x - p.x0)[loaded].mean(axis=0)
    x_star = info["X_load"]
    dv_ref = elastica_tip(k * (x_star / info["length"]) ** 2)[0]
    return {"cells_through": cells_through, "points_per_cell": ppc * ppc, "fbar": fbar,
            "points": int(p.count), "dv": float(-tip[1] / x_star), "dv_elastica": dv_ref,
            "time_s": time.perf_counter() - t0}


#: the footing runs: (B-bar / F-bar options or None, finite strain)
FOOTINGS = {
    "bbar_small": ({}, False),
    "fbar_finite": ({}, True),
    "fbar_finite_plane_split": ({"fbar_split": "plane"}, True),
    "fbar_finite_step_average": ({"fbar_average": "step"}, True),
    "plain_finite": (None, True),
    "plain_small": (None, False),
}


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


def main(out: str | Path = "results/fbar_locking", grids=(2, 4)) -> dict:
    out = prepare(out)
    started = provenance()
    result: dict = {"demo": "fbar_locking", "nu_cantilever": NU, "prandtl": PRANDTL,
                    "cantilever": [], "footing": {}}
    for n in grids:
        for ppc, fbar in ((2, False), (2, True)):
            row = cantilever(n, ppc, fbar)
            result["cantilever"].append(row)
            say(f"cantilever t/h = {n}, {ppc}x{ppc}{' F-bar' if fbar else ''}: tip "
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
    if is_root():
        write_result(out, result, started)
    return result


if __name__ == "__main__":
    main()
