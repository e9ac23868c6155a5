# %% [markdown]
# # A platen of particles: a hardening block compressed to half its height
#
# A prescribed displacement on a grid plane stays on the grid: once the material has moved
# about half a cell away from the plane, the plane's nodes lose their support and the platen
# no longer drives the body (gimpx warns). `gimpx.ParticleDisplacement` prescribes the
# displacement of a set of particles instead, by a penalty acting through the grid functions
# at the particles' faces (`face = "+y"`), which the grid rebuilds at every step where the
# particles are: the condition follows them.
#
# **The block.** A unit square of von Mises material with linear hardening (E = 1000,
# nu = 0.3, sigma_y = 1, H = 100), Hencky finite strain, cpGIMP domains, 2 x 2 points per
# cell, rollers on the base and on the symmetry plane x = 0, free on the right. The top row of
# particles is the platen: u_y = -delta Y prescribed (the homogeneous field, smooth: u_x free),
# pushed by delta = 5 cells (to half the height, vertical stretch l_y = 0.5).
#
# **The closed form.** The motion keeps its principal axes, so the Hencky model is the
# small-strain model in the logarithmic strains; with tau_xx = 0 and e_zz = 0 the Kirchhoff
# stress tau_yy follows from the plane-strain radial return integrated in e_yy = ln l_y
# (`gimpx.analytical.hencky_plane_strain_compression`, converged in its substeps), and the
# platen force per unit undeformed width is tau_yy / l_y.
#
# **The penalty's error** is measured on an elastic block (small strain) against
# E / (1 - nu^2) delta W: O(1 / beta), and with the penalty at the particles' centres an
# O(h) boundary layer that the faces remove.

# %%
"""A platen of particles compresses a hardening von Mises block to half its height."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx import (  # noqa: E402
    BackgroundGrid,
    Dirichlet,
    LinearElastic,
    Loading,
    MaterialPoints,
    ParticleDisplacement,
    Scene,
)
from gimpx.analytical import hencky_plane_strain_compression  # noqa: E402
from gimpx.problems import (  # noqa: E402
    FOLLOWING_BLOCK,
    following_platen_block,
    is_root,
    prepare,
    provenance,
    run_following_block,
    write_result,
)

STEPS_PER_CELL = 20  # load steps per cell of platen travel


# %%
def elastic_error(cells: int, penalty: float, face: str | None) -> tuple[float, float]:
    """The relative error of the platen force of an elastic block (E = 1000, nu = 0.3,
    delta = 0.01 H) against E / (1 - nu^2) delta W, and the penalty's largest gap / delta."""
    E, nu, delta, h = 1e3, 0.3, 0.01, 1.0 / cells
    grid = BackgroundGrid.box([0.0, 0.0], [2.0, 1.0], [2 * cells, cells])
    points = MaterialPoints.seed(grid, 2, 0.0, box=([0.0, 0.0], [1.0, 1.0]))
    platen = ParticleDisplacement([1], value=lambda X: -delta * X[:, 1], penalty=penalty,
                                  box=([0.0, 1.0 - h / 4], [1.0, 1.0]), name="platen",
                                  face=face)
    scene = Scene(grid=grid, points=points, material=LinearElastic(E, nu),
                  effects=[Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller"), platen],
                  loading=Loading(steps=1))
    force = scene.run().history[-1].reactions["platen"][1]
    return float(force / (-E / (1 - nu**2) * delta) - 1.0), float(platen.last_gap / delta)


def main(out: str | Path = "results/following_platen", screenshot: bool = True,
         images: str | Path | None = None, grids=(10, 20), push_cells: float = 5.0) -> dict:
    out = prepare(out)
    started = provenance()
    m = FOLLOWING_BLOCK
    result: dict = {"demo": "following_platen", "material": m, "push_cells": push_cells,
                    "steps_per_cell": STEPS_PER_CELL, "scheme": "cpgimp",
                    "points_per_cell": 2, "penalty": 1e3, "blocks": {}}
    curves = {}
    for cells in grids:
        steps = int(round(STEPS_PER_CELL * push_cells))
        problem = following_platen_block(cells=cells, push_cells=push_cells, steps=steps)
        _, rows = run_following_block(problem)
        stretch = np.array(rows["stretch"])
        exact = -hencky_plane_strain_compression(m["E"], m["nu"], m["sigma_y"],
                                                 m["hardening"], stretch) / stretch
        error = np.array(rows["force"]) / exact - 1.0
        curves[cells] = (stretch, np.array(rows["force"]), exact)
        result["blocks"][str(cells)] = {
            "h": 1.0 / cells, "steps": steps, "failure": rows["failure"],
            "reached_stretch": float(stretch[-1]) if stretch.size else 1.0,
            "force_error_max": float(np.abs(error).max()),
            "force_error_median": float(np.median(np.abs(error))),
            "force_error_last": float(error[-1]),
            "largest_gap_over_h": float(max(rows["gap"]) * cells),
            "newton_iterations_median": float(np.median(rows["iterations"])),
            "newton_iterations_max": int(max(rows["iterations"])),
            "time_s": rows["time"],
        }
        print(cells, result["blocks"][str(cells)], flush=True)

    # the same motion on the grid plane y = H, 1.2 cells on 4 cells (finite strain)
    runs = {}
    for grid_platen in (False, True):
        problem = following_platen_block(cells=4, push_cells=1.2, steps=12,
                                         grid_platen=grid_platen)
        _, rows = run_following_block(problem)
        stretch = np.array(rows["stretch"])
        exact = -hencky_plane_strain_compression(m["E"], m["nu"], m["sigma_y"],
                                                 m["hardening"], stretch) / stretch
        runs["grid_plane" if grid_platen else "particles"] = {
            "failure": rows["failure"],
            "force_error_max": float(np.max(np.abs(np.array(rows["force"]) / exact - 1.0))),
            "force_error_last": float(rows["force"][-1] / exact[-1] - 1.0)}
    result["platen_1.2_cells_h_0.25"] = runs
    print(runs, flush=True)

    # the penalty's error: O(1/beta) on the faces, O(h) at the centres
    betas = (1e1, 1e2, 1e3, 1e4, 1e5)
    face = [elastic_error(4, b, "+y") for b in betas]
    centre = [elastic_error(c, 1e3, None) for c in (4, 8, 16)]
    face_h = [elastic_error(c, 1e3, "+y") for c in (4, 8, 16)]
    errors = np.abs([e for e, _ in face])
    gaps = np.array([g for _, g in face])
    result["penalty"] = {
        "betas": list(betas), "force_error": [e for e, _ in face],
        "gap_over_delta": gaps.tolist(),
        "order_force": (-np.diff(np.log10(errors)) / np.diff(np.log10(betas))).tolist(),
        "order_gap": (-np.diff(np.log10(gaps)) / np.diff(np.log10(betas))).tolist(),
        "cells": [4, 8, 16],
        "centre_force_error": [e for e, _ in centre],
        "face_force_error": [e for e, _ in face_h],
    }
    print(result["penalty"], flush=True)
    if is_root():
        _figure(curves, out / "following_platen.png")
        write_result(out, result, started)
        if images is not None:
            Path(images).mkdir(parents=True, exist_ok=True)
            shutil.copy(out / "following_platen.png", Path(images))
    return result


# %%
def _figure(curves: dict, path: Path) -> None:
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for cells, (stretch, force, exact) in curves.items():
        ax.plot(1 - stretch, force, "o", ms=3, label=f"particles' platen, h = 1/{cells}")
        bx.semilogy(1 - stretch, np.abs(force / exact - 1) + 1e-7, label=f"h = 1/{cells}")
    stretch, _, exact = min(curves.values(), key=lambda c: c[0].min())  # the furthest
    ax.plot(1 - stretch, exact, "k-", label="Hencky closed form")
    ax.set_xlabel("platen travel / H")
    ax.set_ylabel("platen force / (sigma_y0 W)")
    ax.legend()
    bx.set_xlabel("platen travel / H")
    bx.set_ylabel("|force / closed form - 1|")
    bx.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
