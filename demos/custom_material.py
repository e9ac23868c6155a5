# %% [markdown]
# # Your own material, and post-processing the grid field with UFL
#
# gimpx materials are small classes, vectorised over particles. This demo defines, outside the
# package, a strain-stiffening elastic material
#
#     sigma = lam tr(eps) I + 2 mu(eps) eps,     mu(eps) = mu0 (1 + beta eps:eps),
#
# with its exact tangent C = lam I(x)I + 2 mu I_sym + 4 mu0 beta eps(x)eps, runs the column with
# it (Newton now needs a few iterations per step, converging quadratically), and integrates the
# grid displacement of the last step with UFL and DOLFINx.

# %%
"""A user-defined nonlinear elastic material on the column, and UFL post-processing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import gimpx  # noqa: E402
from gimpx.problems import (  # noqa: E402
    is_root,
    prepare,
    provenance,
    rank_sum,
    save_results,
    say,
    self_weight_column,  # noqa: E402
    write_result,
)
from gimpx.solver import convergence_rate  # noqa: E402


class StiffeningElastic(gimpx.Material):
    """sigma = lam tr(eps) I + 2 mu0 (1 + beta eps:eps) eps (plane strain / 3D)."""

    linear = False

    def __init__(self, E: float, nu: float, beta: float) -> None:
        self.lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        self.mu0 = E / (2 * (1 + nu))
        self.beta = beta

    def check(self) -> None:
        if self.mu0 <= 0 or self.beta < 0:
            raise gimpx.GimpxError("StiffeningElastic needs E > 0 and beta >= 0.")

    def update_elastic(self, strain, state, dim):
        eye = np.eye(3)
        norm2 = np.einsum("pij,pij->p", strain, strain)
        mu = self.mu0 * (1 + self.beta * norm2)
        stress = (self.lam * np.trace(strain, axis1=1, axis2=2)[:, None, None] * eye
                  + 2 * mu[:, None, None] * strain)
        e = strain[:, :dim, :dim]
        d = np.eye(dim)
        sym = 0.5 * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d))
        tangent = (self.lam * np.einsum("ij,kl->ijkl", d, d)[None]
                   + 2 * mu[:, None, None, None, None] * sym[None]
                   + 4 * self.mu0 * self.beta * np.einsum("pij,pkl->pijkl", e, e))
        return gimpx.MaterialResponse(stress, tangent)


def main(out: str | Path = "results/custom_material", screenshot: bool = True) -> dict:
    import ufl

    from gimpx._dolfinx import dolfinx

    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    scene = self_weight_column(2, 10, steps=4, E=1e5)
    scene.material = StiffeningElastic(E=1e5, nu=0.0, beta=2e3)
    solver = scene.run(out, overwrite=True)  # the demo owns its folder
    for r in solver.history:
        say(f"step {r.step}: relative residuals " + " ".join(f"{x:.1e}" for x in r.residuals))
    # post-process the last step's grid displacement increment with UFL; in parallel each
    # rank integrates over the cells it owns and the sum is over the ranks
    u = solver.increment
    dx = ufl.Measure("dx", domain=u.function_space.mesh)
    mean_uy = rank_sum(scene.grid.comm, dolfinx.fem.assemble_scalar(dolfinx.fem.form(u[1] * dx)))
    if not is_root():
        return {}
    print(f"integral of the last increment's u_y over the grid: {mean_uy:.4e} m^2")
    if screenshot:  # Newton's residuals: quadratic with the material's own tangent
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4.0))
        for r in solver.history:
            ax.semilogy(range(len(r.residuals)), r.residuals, "o-", label=f"step {r.step}")
        ax.set_xlabel("Newton iteration")
        ax.set_ylabel("relative residual")
        ax.set_title("the stiffening material: Newton with its consistent tangent")
        ax.legend()
        fig.savefig(out / "newton_convergence.png", dpi=120, bbox_inches="tight")
        plt.close(fig)
    results = {"iterations": [r.iterations for r in solver.history],
               "residuals": [r.residuals for r in solver.history],
               "integral_uy_last_step": float(mean_uy)}
    save_results(out, "custom_material", results)
    write_result(out, {"demo": "custom_material", "E": 1e5, "nu": 0.0, "beta": 2e3,
                       "cells": 10, "steps": 4, **results,
                       "newton_rates": [_rate(r.residuals) for r in solver.history]}, started)
    return results


def _rate(residuals: list[float]) -> float | None:
    """The observed Newton order of a step (None with fewer than three residuals above
    round-off)."""
    try:
        return convergence_rate(residuals)
    except ValueError:
        return None


if __name__ == "__main__":
    main()
