# %% [markdown]
# # A softening bar with local plasticity: the answer depends on the grid
#
# A bar of length L in uniaxial stress (1D) is fixed at x = 0 and pulled by a prescribed
# displacement u at x = L. The material is von Mises (in 1D: |sigma| <= sigma_y) with linear
# softening, sigma_y(a) = max(sigma_y0 + H a, 0) with H < 0. The points of the central cell
# are 10 % weaker (``points.state["sigma_y0"]`` lowered after ``material.initial_state``), an
# imperfection that decides where the bar fails.
#
# At the peak sigma_p = 0.9 sigma_y the central cell starts to soften; with a uniform stress
# along the bar the other points unload elastically, so all the softening happens in the
# central cell, of width h. With 2 points per cell whose uGIMP domains lie inside the cell
# the cell strain is uniform, so the softening zone is exactly one cell wide. Past the peak
#
#     u = sigma L / E + h (sigma - sigma_p) / H,      d sigma / d u = 1 / (L/E + h/H),
#
# and the energy dissipated until the stress has dropped to sigma_e is
# h (sigma_p^2 - sigma_e^2) / (2 |H|): both depend on the cell size h and the dissipation
# vanishes as h -> 0. That is the pathology of local softening (the boundary-value problem
# loses ellipticity) that gradient plasticity removes by giving the zone a material width.
#
# If h < L |H| / E the slope d sigma / d u is positive past the peak: the branch snaps back
# (u decreases while sigma falls). Displacement control then has no solution past the peak,
# and Newton fails: we choose E / |H| = 40, so the grids of 5, 9, 17 and 33 cells do not snap
# back and the one of 65 cells does, and we show that failure. (Indirect displacement control
# on the opening of the central cell, :class:`gimpx.IndirectControl`, follows
# snap-back.)

# %%
"""Local softening bar: post-peak slope and dissipated energy depend on the cell size."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    LOCAL_BAR,
    is_root,
    local_softening_bar,
    prepare,
    provenance,
    run_local_softening_bar,
    save_results,
    write_result,
)

E, SIGMA_Y, H, LENGTH, WEAK = (LOCAL_BAR[k] for k in ("E", "sigma_y", "H", "length", "weak"))
GRIDS = (5, 9, 17, 33)
SNAP_BACK_GRID = 65

# The closed forms (post_peak_slope, dissipated_energy), the scene (local_softening_bar) and
# its run (run_local_softening_bar) are in gimpx.problems, where the tests use them too.


# %% [markdown]
# ## Four grids, and the one that snaps back

# %%
def main(out: str | Path = "results/softening_bar_local", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {"E": E, "H": H, "sigma_y": SIGMA_Y, "snap_back_below_h": LENGTH * abs(H) / E}
    for cells in (*GRIDS, SNAP_BACK_GRID):
        problem = local_softening_bar(cells)
        _, rows = run_local_softening_bar(problem)
        if not is_root():
            continue
        rows["h"] = problem.parameters["h"]
        rows["slope_exact"] = problem.parameters["slope"]
        results[str(cells)] = rows
        if rows["failure"] is None:
            print(f"{cells:3d} cells: peak {rows['peak']:.5f}, post-peak slope "
                  f"{rows['slope'] / E:+.4f} E (closed form {rows['slope_exact'] / E:+.4f} E), "
                  f"dissipated {rows['dissipated']:.4e} (closed form "
                  f"{rows['dissipated_exact']:.4e}), plastic points {rows['plastic_points']}")
        else:
            print(f"{cells:3d} cells: snap-back (closed-form slope {rows['slope_exact'] / E:+.2f}"
                  f" E > 0): displacement control stops at {rows['failure']}")
    if not is_root():
        return {}
    _figure(results, out / "softening_bar_local.png")
    save_results(out, "softening_bar_local", results)
    write_result(out, key_numbers(results), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "softening_bar_local.png", Path(images))
    return results


def key_numbers(results: dict) -> dict:
    """The numbers the documentation quotes (results/softening_bar_local/result.json): per
    grid the peak, the post-peak slope and the dissipated energy with their closed forms, the
    plastic points, the largest plastic strain and where a run stopped."""
    out: dict = {"demo": "softening_bar_local",
                 **{k: results[k] for k in ("E", "H", "sigma_y", "snap_back_below_h")},
                 "grids": {}}
    for cells in (*GRIDS, SNAP_BACK_GRID):
        r = results[str(cells)]
        out["grids"][str(cells)] = {
            **{k: r.get(k) for k in ("h", "peak", "slope", "slope_exact", "dissipated",
                                     "dissipated_exact", "plastic_points", "failure")},
            "max_eq_plastic_strain": float(max(r["eq_plastic_strain"]))}
    return out


def _figure(results: dict, path: Path) -> None:
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.3))
    u_peak = WEAK * SIGMA_Y * LENGTH / E
    for cells in (*GRIDS, SNAP_BACK_GRID):
        r = results[str(cells)]
        label = f"{cells} cells (h = L/{cells})"
        if r["failure"] is not None:
            label += ": snap-back, stops at the peak"
        line, = ax0.plot(np.array(r["u"]) / u_peak, np.array(r["sigma"]) / SIGMA_Y, "-",
                         label=label)
        ax1.plot(r["x"], r["eq_plastic_strain"], "o-", ms=3, color=line.get_color(),
                 label=f"{cells} cells")
        if r["failure"] is None:
            s = np.linspace(r["peak"], r["sigma"][-1], 2)
            u = s * LENGTH / E + r["h"] * (s - r["peak"]) / H
            ax0.plot(u / u_peak, s / SIGMA_Y, "k:", lw=0.8)
    ax0.set_xlabel("u / u_peak")
    ax0.set_ylabel("sigma / sigma_y")
    ax0.set_title(f"local softening, H = -E/{E / abs(H):g} (dotted: closed form)")
    ax0.legend(fontsize=7)
    ax1.set_xlabel("x / L")
    ax1.set_ylabel("eq_plastic_strain at the end")
    ax1.set_title("the softening zone is one cell wide")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
