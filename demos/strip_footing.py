# %% [markdown]
# # Rigid strip footing on weightless von Mises soil (Prandtl)
#
# A smooth rigid strip footing of width B is pushed into the surface of a weightless,
# perfectly plastic soil in plane strain. For a Tresca soil of undrained strength c_u the
# exact limit pressure is Prandtl's
#
#     q_u = (2 + pi) c_u = 5.142 c_u,
#
# the same for a smooth and a rough footing (Hill's and Prandtl's mechanisms give the same
# load). In plane strain at collapse the von Mises and Tresca conditions coincide when the
# yield stress is matched in pure shear: the plastic flow is in-plane, so s_zz = 0 and
# sigma_eq = sqrt(3) * (in-plane maximum shear stress), hence c_u = sigma_y / sqrt(3).
#
# **Model.** Symmetry: half of the problem, the footing's half-width B/2 on the soil's top
# grid plane, a roller on the symmetry plane x = 0, rollers on the far side x = 3B and on the
# base y = -2.5B (the mechanism reaches x = 1.5B and a depth of about 0.7B; enlarging the
# block to 5B x 5B changes q_u by 0.2 % on the coarse grid). The footing is a Dirichlet
# condition of kind "displacement" on the top plane, ``within`` 0 <= x <= B/2, on the vertical
# component only (smooth; ``rough=True`` also holds u_x = 0). Its settlement is prescribed
# (displacement control) and q is the footing reaction divided by the half-width.
#
# The grid ends at the soil surface. A grid row above the surface would receive a support of
# the order of the surface heave, i.e. tiny: with one point per cell and such a row Newton
# stalled at a relative residual of 1e-8 in the third step (small-support ill-conditioning,
# see docs/plasticity.md). E / c_u = 1e4 keeps the particle motion to a few per cent of a cell
# (measured: at most 10 %, at the end of the finest run), so the computed limit load is that
# of small-strain theory.
#
# **Locking.** Von Mises flow is isochoric; bilinear (Q1) grid interpolation sampled at many
# points per cell cannot represent isochoric fields freely and overestimates limit loads
# (volumetric locking, Nagtegaal, Parks & Rice 1974). We measure it with 2x2 points per cell
# (uGIMP, and MPM, which is then a 2x2 sub-cell midpoint quadrature of Q1) against one point
# per cell. One point at the cell centre whose domain is the cell is, for uGIMP as for MPM,
# the one-point quadrature of Q1 at the initial positions (the domain average of a Q1
# gradient over the cell is its centre value): uniform reduced integration, which does not
# lock but has hourglass modes; they show as a checkerboard in the plastic strain. The limit
# pressure is the peak of the q-settlement curve (past it the moving particles make q fall
# slightly, which small-strain perfect plasticity does not do).

# %%
"""Prandtl's strip footing: limit pressure (2 + pi) c_u under refinement, and locking."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    PRANDTL,
    gathered,
    is_root,
    prepare,
    provenance,
    run_footing,
    save_results,
    strip_footing,
    write_result,
)
from gimpx.solver import convergence_rate  # noqa: E402

# The scene (:func:`gimpx.problems.strip_footing`) and the run that records q against the
# settlement (:func:`gimpx.problems.run_footing`) are in gimpx.problems, where the tests use
# them too.


# %% [markdown]
# ## Refinement, locking, pictures

# %%
def main(out: str | Path = "results/strip_footing", screenshot: bool = True,
         images: str | Path | None = None, grids=(2, 4, 8), locking_grids=(2, 4)) -> dict:
    """``grids``: cells per footing half-width for uGIMP, 1 point per cell; ``locking_grids``
    for uGIMP and MPM with 2x2 points per cell."""
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {"prandtl": PRANDTL}
    runs = [("ugimp", 1, n) for n in grids]
    runs += [(scheme, 2, n) for scheme in ("ugimp", "mpm") for n in locking_grids]
    finest = None
    for scheme, ppc, n in runs:
        problem = strip_footing(n, ppc, scheme)
        solver, rows = run_footing(problem)
        label = f"{scheme}_{ppc}x{ppc}_n{n}"
        if ppc == 1 and n == max(grids):
            finest = (solver, problem, label)
        if not is_root():
            continue
        results[label] = {k: rows[k] for k in ("settlement", "q", "peak", "error", "failure",
                                               "points", "time", "iterations",
                                               "max_displacement_over_h")}
        results[label]["h_over_B"] = problem.parameters["h"] / problem.parameters["B"]
        print(f"{label:16s} h = B/{2 * n:<3d} {rows['points']:6d} points: peak q = "
              f"{rows['peak']:.4f} c_u, error {100 * rows['error']:+.1f} %, "
              f"{rows['time']:.1f} s" + (f" (stopped: {rows['failure']})"
                                         if rows["failure"] else ""))
        if ppc == 1 and n == min(grids):
            # plastic steps: three Newton iterates above round-off after the first solve
            newton = [r[1:] for r in rows["residuals"]
                      if len([x for x in r[1:] if x > 1e-13]) >= 3][:4]
            rates = [convergence_rate(r) for r in newton]
            results["newton_rates_first_steps"] = rates
            results["newton_residuals_first_plastic_step"] = newton[0]
            print(f"Newton order, first 4 plastic steps at h = B/{2 * n}: "
                  f"{', '.join(f'{r:.2f}' for r in rates)}")
    pictured = gathered(finest[0]) if screenshot and finest is not None else None
    if not is_root():
        return {}
    _curves(results, grids, locking_grids, out / "footing_curves.png")
    names = ["footing_curves.png"]
    if pictured is not None:
        from gimpx.plot import plot_points

        label = finest[2]
        for field, name in (("eq_plastic_strain", "footing_plastic_strain.png"),
                            ("displacement_magnitude", "footing_displacement.png")):
            plotter = plot_points(pictured, field=field, screenshot=out / name,
                                  title=f"{field}, {label}", cmap="magma",
                                  window_size=(1000, 800))
            plotter.close()
            names.append(name)
    save_results(out, "strip_footing", results)
    write_result(out, key_numbers(results, runs), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, Path(images))
    return results


def key_numbers(results: dict, runs) -> dict:
    """The numbers the documentation quotes: per run the peak q / c_u and its error against
    Prandtl's (2 + pi) c_u (for results/strip_footing/result.json)."""
    out: dict = {"demo": "strip_footing", "reference": "Prandtl: q_u = (2 + pi) c_u",
                 "prandtl": PRANDTL, "runs": {}}
    for scheme, ppc, n in runs:
        label = f"{scheme}_{ppc}x{ppc}_n{n}"
        r = results[label]
        out["runs"][label] = {"scheme": scheme, "points_per_cell": ppc * ppc,
                              "h_over_B": r["h_over_B"], "points": r["points"],
                              "steps": len(r["q"]) - 1, "peak_q_over_c_u": r["peak"],
                              "error": r["error"], "failure": r["failure"],
                              "time_s": r["time"]}
    return out


def _curves(results: dict, grids, locking_grids, path: Path) -> None:
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.3))
    for n in grids:
        r = results[f"ugimp_1x1_n{n}"]
        ax0.plot(r["settlement"], r["q"], "-", label=f"uGIMP 1x1, h = B/{2 * n}")
    for scheme, style in (("ugimp", "--"), ("mpm", ":")):
        for n in locking_grids:
            r = results[f"{scheme}_2x2_n{n}"]
            ax0.plot(r["settlement"], r["q"], style, label=f"{scheme} 2x2, h = B/{2 * n}")
    ax0.axhline(PRANDTL, color="k", lw=0.8)
    ax0.text(0.0002, PRANDTL + 0.1, "(2 + pi) c_u")
    ax0.set_xlabel("settlement / B")
    ax0.set_ylabel("q / c_u")
    ax0.set_title("smooth strip footing, E / c_u = 1e4, nu = 0.3")
    ax0.legend(fontsize=7, loc="lower right")
    h = np.array([results[f"ugimp_1x1_n{n}"]["h_over_B"] for n in grids])
    e = np.array([results[f"ugimp_1x1_n{n}"]["error"] for n in grids])
    ax1.loglog(h, 100 * np.abs(e), "o-", label="uGIMP 1x1 (peak)")
    for scheme, style in (("ugimp", "s--"), ("mpm", "^:")):
        h2 = np.array([results[f"{scheme}_2x2_n{n}"]["h_over_B"] for n in locking_grids])
        e2 = np.array([results[f"{scheme}_2x2_n{n}"]["error"] for n in locking_grids])
        ax1.loglog(h2, 100 * np.abs(e2), style, label=f"{scheme} 2x2 (end, still rising)")
    ax1.set_xlabel("h / B")
    ax1.set_ylabel("| q / ((2 + pi) c_u) - 1 |  (%)")
    ax1.set_title("limit pressure error")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
