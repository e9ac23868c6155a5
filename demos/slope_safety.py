# %% [markdown]
# # Factor of safety of a homogeneous slope by strength reduction
#
# Griffiths & Lane (1999, "Slope stability analysis by finite elements", Geotechnique 49(3)
# 387-403), example 1: a 2:1 slope (26.57 degrees) of height H = 10 m in soil of unit weight
# gamma = 20, c' / (gamma H) = 0.05 and phi' = 20 degrees, the crest 1.2 H behind the top of
# the face, the toe on a rigid base (depth factor D = 1), E = 1e5, nu = 0.3. Griffiths & Lane
# report a finite-element factor of safety of about 1.4 and quote 1.38 from Bishop &
# Morgenstern's (1960) charts.
#
# **Reference.** Bishop's simplified method of slices on circles
# (:func:`gimpx.limit_equilibrium.bishop_slope`, the critical circle searched; the same code
# gives the vertical cut's 3.83 of Taylor 1937 in the tests) computed here for the same
# slope, which reproduces the chart value.
#
# **Study.** :func:`gimpx.safety.factor_of_safety`: every trial divides c' and tan(phi') by F
# and brings gravity on in three load steps (load factors 0.5, 0.8, 1); a trial fails when a
# step does not converge after four halvings; F is bracketed and bisected to 0.5 %. The soil
# is Mohr-Coulomb with associated flow, uGIMP with one point per cell (Q1 with one point per
# cell does not lock), the points fixed (small strain), on three grids.

# %%
"""Strength reduction on Griffiths & Lane's homogeneous slope against Bishop's method."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from gimpx.limit_equilibrium import bishop_slope
from gimpx.problems import (
    GL_SLOPE,
    homogeneous_slope,
    is_root,
    prepare,
    provenance,
    save_results,
    write_result,
)
from gimpx.safety import factor_of_safety, mechanism_picture

#: the values Griffiths & Lane (1999) give for their example 1
GRIFFITHS_LANE_FE = 1.4
BISHOP_MORGENSTERN_CHARTS = 1.38


def bishop_reference() -> tuple[float, tuple[float, float, float]]:
    """Bishop's simplified F of the slope and its critical circle (x_c, y_c, R)."""
    s = GL_SLOPE
    c = s["c_over_gamma_H"] * s["gamma"] * s["height"]
    return bishop_slope(s["height"], s["run"], s["crest"], c, s["phi"], s["gamma"])


# %% [markdown]
# ## The study on three grids

# %%
def main(out: str | Path = "results/slope_safety", grids=(10, 20, 40), tolerance=0.005,
         images: str | Path | None = None, points_per_cell: int = 1,
         dilation: float | None = None, bbar: str | None = None,
         dilatancy: str = "local", material: str = "mc") -> dict:
    """Run the study on each grid (cells per H) with ``points_per_cell`` points per cell and
    axis, the dilation angle ``dilation`` (None: associated flow) and, with ``bbar`` ("group",
    "cell" or "centre"), B-bar over that patch (``dilatancy = "patch"``: the plastic
    dilatancy averaged over it too, :class:`gimpx.BBar`; Drucker-Prager only), the soil
    ``material`` ("mc" Mohr-Coulomb, "dp" plane-strain-fitted Drucker-Prager); write the
    mechanism
    picture of the finest, ``slope_safety.json`` (every trial) and ``result.json`` (the key
    numbers).

    Returns:
        Per grid: F, the bracket, the error against Bishop's F, the trials, the time.
    """
    out = prepare(out)
    started = provenance()
    t0 = time.perf_counter()
    bishop, circle = bishop_reference()
    results: dict = {"bishop": bishop, "bishop_circle": circle,
                     "bishop_time_s": time.perf_counter() - t0,
                     "griffiths_lane_fe": GRIFFITHS_LANE_FE,
                     "bishop_morgenstern_charts": BISHOP_MORGENSTERN_CHARTS, "runs": {}}
    print(f"Bishop's simplified method: F = {bishop:.4f} (circle {circle})")
    finest = None
    for n in grids:
        problem = homogeneous_slope(n, points_per_cell, dilation=dilation, material=material)
        if bbar is not None:
            from gimpx.kinematics import BBar

            problem.scene.effects.append(BBar(patch=bbar, dilatancy=dilatancy))
        t0 = time.perf_counter()
        result = factor_of_safety(problem.scene, lower=1.0, tolerance=tolerance)
        elapsed = time.perf_counter() - t0
        finest = result
        results["runs"][f"n{n}"] = {
            "cells_per_H": n, "points_per_cell": points_per_cell ** 2, "dilation": dilation,
            "bbar": bbar, "dilatancy": dilatancy, "material": material,
            "points": problem.scene.points.count,
            "factor_of_safety": result.factor, "failed_at": result.failed_at,
            "vs_bishop": result.factor / bishop - 1.0,
            "vs_griffiths_lane_fe": result.factor / GRIFFITHS_LANE_FE - 1.0,
            "trials": len(result.trials), "time_s": elapsed,
            "trial_list": result.to_dict()["trials"]}
        print(f"H/h = {n:3d}: F = {result.factor:.4f} (fails at {result.failed_at:.4f}), "
              f"{100 * (result.factor / bishop - 1):+.2f} % against Bishop, "
              f"{len(result.trials)} trials, {elapsed:.0f} s")
    if not is_root():
        return {}
    names = []
    if finest is not None:
        mechanism_picture(finest, out / "slope_safety_mechanism.png",
                          title=f"Griffiths & Lane's slope, H/h = {max(grids)}:")
        names.append("slope_safety_mechanism.png")
    save_results(out, "slope_safety", results)
    key = {"demo": "slope_safety",
           "reference": "Bishop's simplified method (gimpx.limit_equilibrium.bishop_slope); "
                        "Griffiths & Lane 1999 example 1: FE about 1.4, Bishop & Morgenstern "
                        "charts 1.38",
           "bishop": bishop, "griffiths_lane_fe": GRIFFITHS_LANE_FE,
           "bishop_morgenstern_charts": BISHOP_MORGENSTERN_CHARTS, "tolerance": tolerance,
           "runs": {k: {kk: v for kk, v in r.items() if kk != "trial_list"}
                    for k, r in results["runs"].items()}}
    write_result(out, key, started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, Path(images))
    return results


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points-per-cell", type=int, default=1,
                        help="points per cell and axis (default 1)")
    parser.add_argument("--grids", type=int, nargs="+", default=[10, 20, 40],
                        help="cells over the height H (default 10 20 40)")
    parser.add_argument("--dilation", type=float,
                        help="the dilation angle in degrees (default: the friction angle)")
    parser.add_argument("--bbar", choices=("group", "cell", "centre"),
                        help="B-bar over the stencil groups, the cells (fractions) or the "
                             "cells of the points' centres")
    parser.add_argument("--dilatancy", choices=("local", "patch"), default="local",
                        help="with --bbar group or centre: 'patch' averages the plastic "
                             "dilatancy over the patch too (default local)")
    parser.add_argument("--material", choices=("mc", "dp"), default="mc",
                        help="Mohr-Coulomb (default) or plane-strain-fitted Drucker-Prager")
    parser.add_argument("--out", default="results/slope_safety")
    args = parser.parse_args()
    default = (args.points_per_cell == 1 and args.grids == [10, 20, 40]
               and args.dilation is None and args.bbar is None
               and args.dilatancy == "local" and args.material == "mc")
    main(out=args.out, grids=tuple(args.grids), points_per_cell=args.points_per_cell,
         dilation=args.dilation, bbar=args.bbar, dilatancy=args.dilatancy,
         material=args.material,
         images=Path(__file__).resolve().parents[1] / "docs" / "images" if default else None)
