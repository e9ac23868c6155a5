# %% [markdown]
# # Large deflection of a cantilever under a dead end load, against the elastica
#
# A plane-strain beam (length L = 10 m, thickness t = 1 m, nu = 0, so the bending stiffness
# per unit width is EI = E t^3 / 12) is clamped at x = 0 and loaded at its free end by a
# vertical dead load P, shared equally by the material points of the last column. The load is
# raised in 20 equal steps to P L^2 / EI = 10, where the tip has dropped by 0.81 L and moved
# back by 0.55 L (tip rotation 82 degrees). The finite-strain effect (updated Lagrangian,
# Hencky elasticity) carries the large rotations.
#
# The reference is the elastica (Euler-Bernoulli, inextensible, shear-rigid) of
# `gimpx.analytical.elastica_tip`, solved by quadrature of its first integral and checked by a
# shooting solution of theta'' = -(P/EI) cos(theta). The loaded points sit at
# X* = L - h/(2 n_ppc), not at X = L, so the reference is the elastica of a beam of length X*
# (k* = P X*^2 / EI), and deflections are given in units of X*. The tip deflection of the
# simulation is the mean displacement of the loaded column of points (its mid-height for a
# plane section).
#
# The clamp is the grid boundary x = 0 (Dirichlet "fixed" on that plane, `within` the beam's
# height), so no grid node lies behind the clamp: a node behind it would be reached only by
# the tiny parts of the first column's domains that stretch past x = 0, which makes the
# tangent nearly singular (see docs/finite_strain.md, "weakly supported nodes").

# %%
"""A cantilever under a dead end load up to P L^2 / EI = 10, against the elastica."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.analytical import elastica_shape, elastica_tip  # noqa: E402
from gimpx.problems import (  # noqa: E402
    gathered,
    is_root,
    prepare,
    provenance,
    run_cantilever,
    save_results,
    say,
    write_result,
)

L, T, E = 10.0, 1.0, 1.0e5


# The scene (:func:`gimpx.problems.cantilever_scene`) and the run that records the tip against
# the elastica after every step (:func:`gimpx.problems.run_cantilever`) are in gimpx.problems,
# where the tests use them too.


# %% [markdown]
# ## Runs
# cpGIMP with 4 cells through the thickness and 2 x 2 points per cell is the reference run;
# uGIMP on the same and on a finer grid, and MPM, for comparison. cpGIMP with 8 cells through
# the thickness is run to show where the solver currently stops (weakly supported nodes).
# The runs without the ghost penalty have no stabilisation at all (``small_supports =
# "drop"``): they show what the weakly supported nodes do to the scheme on its own.

# %%
NONE = "drop"  # no stabilisation of weakly supported nodes
RUNS = (
    {"scheme": "cpgimp", "cells_through": 4, "ghost": 0.1},
    {"scheme": "cpgimp", "cells_through": 8, "ghost": 0.1},
    {"scheme": "cpgimp", "cells_through": 4, "small_supports": NONE},
    {"scheme": "ugimp", "cells_through": 4, "small_supports": NONE},
    {"scheme": "ugimp", "cells_through": 6, "small_supports": NONE},
    {"scheme": "mpm", "cells_through": 4, "small_supports": NONE},
    {"scheme": "cpgimp", "cells_through": 8, "small_supports": NONE},
)


def _label(run: dict) -> str:
    ghost = ", ghost penalty" if run.get("ghost") else ""
    return f"{run['scheme']}, {run['cells_through']} cells/t{ghost}"


def key_numbers(results: dict) -> dict:
    """The numbers the documentation quotes (results/cantilever/result.json): per run the
    tip errors against the elastica at every converged load, where a run stopped, its time."""
    out: dict = {"demo": "cantilever", "reference": "the elastica (gimpx.analytical)",
                 "runs": {}}
    for r in results["runs"]:
        out["runs"][_label(r)] = {"k": r["k"], "dv_error": r["dv_error"],
                                  "dh_error": r["dh_error"], "failed_after_k": r["failed_at"],
                                  "points": r["points"], "time_s": r["time"]}
    return out


def main(out: str | Path = "results/cantilever", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {"L": L, "t": T, "E": E, "nu": 0.0, "steps": 20, "k_max": 10.0,
                     "points_per_cell": 2, "runs": []}
    scenes = {}
    for run in RUNS:
        r = run_cantilever(**run)
        scenes[_label(run)] = r.pop("scene")
        results["runs"].append(r)
        if r["k"]:
            status = (f"k = {r['k'][-1]:5.2f}: dv/L* = {r['dv'][-1]:.4f} (elastica "
                      f"{r['dv_ref'][-1]:.4f}, {100 * r['dv_error'][-1]:+.2f} %), dh/L* = "
                      f"{r['dh'][-1]:.4f} ({r['dh_ref'][-1]:.4f}, "
                      f"{100 * r['dh_error'][-1]:+.2f} %)")
        else:
            status = "no step converged"
        if r["failed_at"] is not None:
            status += f"; stopped after k = {r['failed_at']:.3g}: {r['message'][:90]}"
        say(f"{_label(run):20s} {r['time']:5.1f} s  {status}")
    pictured = gathered(scenes[_label(RUNS[0])]) if screenshot else None  # on rank 0
    if not is_root():
        return {}

    # Load-deflection curves and errors
    k_fine = np.linspace(0.0, 10.0, 101)
    dv_e, dh_e, _ = elastica_tip(k_fine)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.3))
    ax0.plot(dv_e, k_fine, "k-", lw=1.5, label="elastica, vertical")
    ax0.plot(dh_e, k_fine, "k--", lw=1.5, label="elastica, horizontal")
    for r, marker in zip(results["runs"], "osd^v<>", strict=True):
        if not r["k"]:
            continue
        label = _label(r)
        line, = ax0.plot(r["dv"], r["k"], marker, ms=4, mfc="none", label=label)
        ax0.plot(r["dh"], r["k"], marker, ms=4, color=line.get_color())
        ax1.plot(r["k"], 100 * np.array(r["dv_error"]), marker + "-", color=line.get_color(),
                 ms=4, label=f"{label}, vertical")
        ax1.plot(r["k"], 100 * np.array(r["dh_error"]), marker + ":", color=line.get_color(),
                 ms=4, mfc="none", label=f"{label}, horizontal")
    ax0.set_xlabel("tip deflection / L  (vertical: filled curve, horizontal: dashed)")
    ax0.set_ylabel("P L^2 / EI")
    ax0.set_title("load-deflection, 20 load steps")
    ax0.legend(fontsize=7)
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.set_xlabel("P L^2 / EI")
    ax1.set_ylabel("error against the elastica (%)")
    ax1.set_title("tip deflection error")
    ax1.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "cantilever.png", dpi=120)
    plt.close(fig)

    if screenshot:
        import pyvista

        from gimpx.plot import plot_points

        plotter = plot_points(pictured, "von_mises", show_grid=scenes[_label(RUNS[0])].grid,
                              title="cpGIMP, P L^2/EI = 10; red: elastica centreline",
                              window_size=(900, 900))
        x_star = results["runs"][0]["X_load"]
        xs, ys = elastica_shape(10.0 * (x_star / L) ** 2)
        line = np.column_stack([xs * x_star, ys * x_star + 0.5 * T, np.full(xs.size, 0.1)])
        plotter.add_mesh(pyvista.lines_from_points(line), color="red", line_width=3)
        plotter.screenshot(str(out / "cantilever_points.png"))
        plotter.close()
    save_results(out, "cantilever", results)
    write_result(out, key_numbers(results), started)
    return results


if __name__ == "__main__":
    main()
