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
# on the opening of the central cell, :class:`gimpx.control.IndirectControl`, follows
# snap-back.)

# %%
"""Local softening bar: post-peak slope and dissipated energy depend on the cell size."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import gathered, is_root, plt, prepare, save_results  # noqa: E402

import gimpx  # noqa: E402
from gimpx.solver import Solver  # noqa: E402

E, SIGMA_Y, H, LENGTH, WEAK = 2e4, 2.0, -2e4 / 40.0, 1.0, 0.9
GRIDS = (5, 9, 17, 33)
SNAP_BACK_GRID = 65


# %% [markdown]
# ## Closed forms

# %%
def post_peak_slope(h: float, E: float = E, H: float = H, L: float = LENGTH) -> float:
    """d sigma / d u past the peak with a softening zone of width h: 1 / (L/E + h/H)."""
    return 1.0 / (L / E + h / H)


def dissipated_energy(h: float, sigma_p: float, sigma_e: float, H: float = H) -> float:
    """Plastic work per unit area in a zone of width h from sigma_p down to sigma_e."""
    return h * (sigma_p**2 - sigma_e**2) / (2.0 * abs(H))


# %% [markdown]
# ## The scene

# %%
def build_scene(cells: int, points_per_cell: int = 2, scheme: str = "ugimp",
                drop: float = 0.95, steps_to_peak: int = 20) -> gimpx.Scene:
    """The bar on ``cells`` cells (odd, so that a cell holds the centre), weak central cell.

    Steps of u_peak / steps_to_peak up to the peak, then equal steps of about that size until
    the closed form gives sigma = (1 - drop) sigma_p (or 3 u_peak when the branch snaps
    back). ``scene.bar`` holds h, u_peak, the closed-form slope and u_end.
    """
    if cells % 2 == 0:
        raise gimpx.GimpxError(f"use an odd number of cells (got {cells}) so that one cell "
                               "holds the centre of the bar.")
    grid = gimpx.BackgroundGrid.box([0.0], [LENGTH], [cells])
    points = gimpx.MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = gimpx.VonMises(E, 0.0, SIGMA_Y, hardening=H, residual_yield=0.0)
    h = LENGTH / cells
    points.state = material.initial_state(points.count)
    weak = np.abs(points.x[:, 0] - 0.5 * LENGTH) < 0.5 * h
    points.state["sigma_y0"][weak] = WEAK * SIGMA_Y
    sigma_p = WEAK * SIGMA_Y
    u_peak = sigma_p * LENGTH / E
    slope = post_peak_slope(h)
    u_end = u_peak - drop * sigma_p / slope if slope < 0 else 3.0 * u_peak
    du = u_peak / steps_to_peak
    post = int(np.ceil((u_end - u_peak) / du))
    u = np.concatenate([np.arange(1, steps_to_peak + 1) * du,
                        u_peak + np.arange(1, post + 1) * (u_end - u_peak) / post])
    effects = [gimpx.Dirichlet(0, 0.0, "fixed"),
               gimpx.Dirichlet(0, LENGTH, "displacement", components=[0], value=u_end,
                               name="end")]
    scene = gimpx.Scene(grid=grid, points=points, material=material, effects=effects,
                        scheme=scheme, loading=gimpx.Loading(factors_=list(u / u_end)),
                        name=f"softening_bar_{cells}")
    scene.bar = {"h": h, "sigma_p": sigma_p, "u_peak": u_peak, "u_end": u_end,
                 "slope": slope}
    return scene


def run(scene: gimpx.Scene) -> tuple[Solver, dict]:
    """Run until the end or the first failed step; force (stress) against displacement (in
    parallel the final plastic strain profile, from the particles, is on rank 0 only)."""
    scene.validate()
    solver = Solver(scene)
    u_end = scene.bar["u_end"]
    rows: dict = {"u": [0.0], "sigma": [0.0], "failure": None}
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            rows["u"].append(float(lam) * u_end)
            rows["sigma"].append(record.reactions["end"][0])
    except gimpx.ConvergenceError:
        rows["failure"] = f"u / u_peak = {solver.load_factor * u_end / scene.bar['u_peak']:.3f}"
    u, s = np.array(rows["u"]), np.array(rows["sigma"])
    peak = int(np.argmax(s))
    rows["peak"] = float(s[peak])
    if len(s) > peak + 2:
        post = slice(peak + 1, len(s))
        rows["slope"] = float(np.polyfit(u[post], s[post], 1)[0])
        work = float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(u)))
        rows["dissipated"] = work - s[-1] ** 2 * LENGTH / (2.0 * E)
        rows["dissipated_exact"] = dissipated_energy(scene.bar["h"], rows["peak"], s[-1])
    p = gathered(solver)  # all the points on rank 0, None on the others
    if p is None:
        return solver, rows
    x = p.x0[:, 0]
    order = np.argsort(x)
    rows["x"] = x[order].tolist()
    rows["eq_plastic_strain"] = p.state["eq_plastic_strain"][order].tolist()
    rows["plastic_points"] = int(np.count_nonzero(p.state["eq_plastic_strain"]))
    return solver, rows


# %% [markdown]
# ## Four grids, and the one that snaps back

# %%
def main(out: str | Path = "results/softening_bar_local", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = prepare(out)
    results: dict = {"E": E, "H": H, "sigma_y": SIGMA_Y, "snap_back_below_h": LENGTH * abs(H) / E}
    for cells in (*GRIDS, SNAP_BACK_GRID):
        scene = build_scene(cells)
        _, rows = run(scene)
        if not is_root():
            continue
        rows["h"] = scene.bar["h"]
        rows["slope_exact"] = scene.bar["slope"]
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
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "softening_bar_local.png", Path(images))
    return results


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
