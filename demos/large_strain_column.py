# %% [markdown]
# # A Hencky column under self-weight at large strain: MPM, uGIMP and cpGIMP
#
# The column of `gimpx.problems.self_weight_column` (plane strain, nu = 0, rollers on the sides
# and the base, l0 = 10 m, rho0 = 80 kg/m^3, g = 10 m/s^2) is made soft, E = 25 kPa, so that
# rho0 g l0 / E = 0.32: the base is compressed by 22 % (stretch 0.779) and the top settles by
# 12.4 % of l0. With the finite-strain effect (updated Lagrangian, Hencky elasticity) the exact
# solution is known in closed form (`gimpx.analytical`, derived in docs/finite_strain.md):
#
# * the Cauchy stress sigma_yy(Y) = -rho0 g (l0 - Y) stays exact at any strain (the mass
#   above a point is conserved);
# * the stretch is lam(Y) = W(q)/q with q = rho0 g (l0 - Y)/E and W the Lambert W function,
#   and the displacement u(Y) = int_0^Y (lam - 1) dY' has the closed form (C3).
#
# Two error measures, both volume-weighted over all points (reference volumes V0):
# e_sigma = mean |sigma_yy - sigma_exact| / (rho0 g l0) (`gimpx.problems.column_error`) and
# e_u = mean |u_y - u(Y)| / s with s the exact top settlement
# (`gimpx.analytical.hencky_column_displacement_error`).

# %%
"""Large-strain Hencky column: stress and displacement errors of MPM, uGIMP and cpGIMP."""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx.analytical import (  # noqa: E402
    hencky_column_displacement,
    hencky_column_displacement_error,
    hencky_column_settlement,
)
from gimpx.problems import (  # noqa: E402
    column_error,
    column_stress_exact,
    gathered,
    is_root,
    prepare,
    provenance,
    save_results,
    say,
    self_weight_column,
    write_result,
)
from gimpx.solver import convergence_rate  # noqa: E402

GRIDS = (10, 20, 40, 80)
SCHEMES = ("mpm", "ugimp", "cpgimp")
E, RHO, G, L0 = 2.5e4, 80.0, 10.0, 10.0
STEPS = 20


def large_strain_column(cells: int, scheme: str, steps: int = STEPS) -> gimpx.Scene:
    """The soft column with the finite-strain effect (20 load steps by default).

    The schemes are compared on their own, without the stabilisation of weakly supported
    nodes (``small_supports = "drop"``): the top nodes lose support as the column settles, and
    the default extension of those nodes lowers the errors (docs/empty_cells.md) but is not
    what this comparison of the schemes is about."""
    scene = self_weight_column(2, cells, scheme=scheme, E=E, height=L0, density=RHO, g=G,
                               steps=steps)
    scene.effects.append(gimpx.FiniteStrain())
    scene.small_supports = "drop"
    return scene


def newton_rates(solver) -> list[float]:
    """Observed Newton order of every step with at least three residuals above round-off."""
    rates = []
    for record in solver.history:
        try:
            rates.append(convergence_rate(record.residuals))
        except ValueError:  # fewer than three residuals above round-off
            pass
    return rates


# %% [markdown]
# ## Refinement study
# Four grids for each scheme; each run takes well under a second.

# %%
def main(out: str | Path = "results/large_strain_column", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    settlement = hencky_column_settlement(L0, E, RHO, G)
    results: dict = {"E": E, "rho": RHO, "g": G, "l0": L0, "steps": STEPS,
                     "settlement_exact": settlement, "settlement_ratio": settlement / L0}
    say(f"exact settlement {settlement:.5f} m = {100 * settlement / L0:.2f} % of l0")
    profiles = {}
    pictured = {}
    for scheme in SCHEMES:
        e_s, e_u, tops, tops_exact, rates, iterations, times = [], [], [], [], [], [], []
        for cells in GRIDS:
            scene = large_strain_column(cells, scheme)
            t0 = time.perf_counter()
            solver = scene.run()
            times.append(time.perf_counter() - t0)
            e_s.append(column_error(scene, L0, RHO, G))
            rates.append(float(np.min(newton_rates(solver))))
            its = [r.iterations for r in solver.history]
            iterations.append([min(its), max(its)])
            p = gathered(scene)  # all the points on rank 0, None on the others
            if p is None:
                continue
            e_u.append(hencky_column_displacement_error(p, L0, E, RHO, G))
            top = np.argmax(p.x0[:, 1])
            tops.append(float(-p.displacement[top, 1]))
            tops_exact.append(float(-hencky_column_displacement(p.x0[top, 1], L0, E, RHO, G)))
            if cells == 40:
                profiles[scheme] = p.copy()
            if cells == 20:
                pictured[scheme] = (p, scene.grid)
        if not is_root():
            continue
        order_s = np.log2(np.array(e_s[:-1]) / np.array(e_s[1:])).tolist()
        order_u = np.log2(np.array(e_u[:-1]) / np.array(e_u[1:])).tolist()
        results[scheme] = {"cells": list(GRIDS), "stress_error": e_s, "stress_order": order_s,
                           "displacement_error": e_u, "displacement_order": order_u,
                           "top_point_settlement": tops,
                           "top_point_settlement_exact": tops_exact,
                           "min_newton_rate": rates, "newton_iterations": iterations,
                           "time": times}
        print(f"{scheme:7s} e_sigma {np.round(e_s, 6).tolist()} orders "
              f"{np.round(order_s, 2).tolist()}")
        print(f"{'':7s} e_u     {np.format_float_scientific(e_u[0], 2)} .. "
              f"{np.format_float_scientific(e_u[-1], 2)} orders {np.round(order_u, 2).tolist()}"
              f"  min Newton rate {min(rates):.2f}")
    if not is_root():
        return {}

    # Pictures: error under refinement, profiles, the deformed column
    h = L0 / np.array(GRIDS)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    for scheme, marker in zip(SCHEMES, "osd", strict=True):
        r = results[scheme]
        axes[0].loglog(h, r["stress_error"], marker + "-", label=f"{scheme} stress")
        axes[0].loglog(h, r["displacement_error"], marker + "--", label=f"{scheme} displ.")
    axes[0].loglog(h, 0.5 * (h / h[0]) * results["cpgimp"]["stress_error"][0], "k:", lw=1,
                   label="slope 1")
    axes[0].loglog(h, 0.5 * (h / h[0]) ** 2 * results["cpgimp"]["displacement_error"][0], "k-.",
                   lw=1, label="slope 2")
    axes[0].set_xticks(h, [f"{v:g}" for v in h])
    axes[0].minorticks_off()
    axes[0].set_xlabel("cell size h (m)")
    axes[0].set_ylabel("error")
    axes[0].set_title(f"errors, {STEPS} load steps")
    axes[0].legend(fontsize=7)
    y_exact = np.linspace(0.0, L0, 201)
    for scheme in SCHEMES:
        p = profiles[scheme]
        axes[1].plot(-p.stress[:, 1, 1] / 1e3, p.x0[:, 1], ".", ms=3, label=scheme)
        axes[2].plot(p.displacement[:, 1], p.x0[:, 1], ".", ms=3, label=scheme)
    p = profiles["cpgimp"]
    order = np.argsort(p.x0[:, 1])
    axes[1].plot(-column_stress_exact(p, L0, RHO, G)[order] / 1e3, p.x0[order, 1], "k-",
                 label="exact")
    axes[2].plot(hencky_column_displacement(y_exact, L0, E, RHO, G), y_exact, "k-",
                 label="exact (C3)")
    axes[1].set_xlabel("-sigma_yy (kPa)")
    axes[1].set_title("Cauchy stress, 40 cells")
    axes[2].set_xlabel("u_y (m)")
    axes[2].set_title("displacement, 40 cells")
    for ax in axes[1:]:
        ax.set_ylabel("initial height Y (m)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "large_strain_column.png", dpi=120)
    plt.close(fig)
    if screenshot:
        from gimpx.plot import plot_points

        points, grid = pictured["cpgimp"]
        plotter = plot_points(points, "stress_yy", show_grid=grid,
                              screenshot=out / "large_strain_column_points.png",
                              title=f"cpGIMP, 20 cells: top settles\n"
                                    f"{100 * settlement / L0:.1f} % of l0 (initial top y = 10)",
                              window_size=(500, 900))
        plotter.close()
    save_results(out, "large_strain_column", results)
    write_result(out, {"demo": "large_strain_column", **results}, started)
    return results


# %% [markdown]
# ## Load steps against cell size (optional study, about 20 s)
# The stress error of cpGIMP also depends on how far the points move per load step compared
# with a cell: `steps_study()` prints e_sigma / e_u for grids x numbers of load steps.

# %%
def steps_study(grids=(20, 40, 80, 160), steps=(10, 20, 40, 80), scheme="cpgimp") -> dict:
    """e_sigma and e_u of ``scheme`` for every pair (cells, load steps) (on rank 0; {} on
    the other ranks)."""
    table = {}
    for cells in grids:
        row = []
        for n in steps:
            scene = large_strain_column(cells, scheme, steps=n)
            scene.run()
            e_s = column_error(scene, L0, RHO, G)
            p = gathered(scene)  # all the points on rank 0, None on the others
            if p is not None:
                row.append((e_s, hencky_column_displacement_error(p, L0, E, RHO, G)))
        if not is_root():
            continue
        table[cells] = row
        print(f"{cells:4d} cells: " + "  ".join(f"{n} steps {a:.2e}/{b:.2e}"
                                                 for n, (a, b) in zip(steps, row, strict=True)))
    return table


if __name__ == "__main__":
    main()
