# %% [markdown]
# # A softening bar: gradient plasticity is mesh objective, the local model is not
#
# A bar of length L = 10 (uniaxial stress, E = 1000) is fixed at x = 0 and shortened by a
# prescribed end displacement u at x = L. A weak zone of width w = 1 in the middle yields at
# sigma_y = 0.9 (elsewhere 1.0) and softens linearly with H = -50
# (:func:`gimpx.problems.softening_bar`), 4 points per cell, 25 load steps to u = 0.0125.
#
# **Gradient plasticity** (de Borst & Muehlhaus 1992; seed sec. 3.2): the yield function
# f = |sigma| - sigma_y(kappa) + c kappa'' makes the 1D softening zone 2 pi sqrt(-c/H) wide.
# With c from ``GradientPlasticity.from_band_width(1.0, -50)`` the zone is exactly the weak
# zone, and the closed form is (:func:`gimpx.problems.softening_bar_stress`,
# :func:`gimpx.problems.softening_bar_kappa`)
#
#     elastic:    sigma = E u / L                          up to sigma = 0.9,
#     softening:  u = sigma L / E + w (sigma - 0.9) / H,   d sigma / d u = 1 / (L/E + w/H),
#     profile:    kappa(x) = A (1 + cos(2 pi (x - L/2) / w)),   A = (sigma - 0.9) / H,
#
# the same on every grid: the curves must converge to it. The plastic strain in the elastic law
# is the cell mean of kappa (``plastic_strain="cell"``, the default; docs/gradient_plasticity.md):
# the GIMP strain is constant in a cell, and a plastic strain varying inside it would act as an
# extra gradient term E h^2 / 12. The default form of the gradient term ("gradient", integrated
# by parts) is run, and the Laplacian form of eq (32) as written (``gradient_laplacian``).
#
# **The local model** (no gradient term) has no length scale. In the symmetric bar every point
# of the weak zone has the same stress, and Newton follows the branch on which the whole weak
# zone softens uniformly: its width is that of the imperfection, which happens to be w here.
# That branch is unstable: the weak zone may as well localise into any part of it. A
# perturbation shows it: the cell [L/2, L/2 + h] made 0.1 % weaker (``PERTURBATION``) takes
# all the softening, so the zone is one cell and
#
#     u = sigma L / E + h (sigma - sigma_p) / H,           d sigma / d u = 1 / (L/E + h/H),
#
# which depends on h and, for h < L |H| / E = 0.5, snaps back (u falls with sigma): a
# prescribed end displacement cannot follow it, and Newton fails just past the peak on every
# grid. The gradient model with the same perturbation keeps its zone of width w.
# (``demos/softening_bar_local.py`` follows the local pathology on coarser grids where it
# does not snap back.)

# %%
"""Softening bar: gradient plasticity against the closed form on 4 grids, the local model's
dependence on the grid and on a 0.1 % perturbation."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx import problems  # noqa: E402
from gimpx.gradient import GradientPlasticity  # noqa: E402
from gimpx.problems import (  # noqa: E402
    gathered,
    is_root,
    prepare,
    provenance,
    save_results,
    write_result,
)
from gimpx.solver import Solver  # noqa: E402

GRIDS = (80, 160, 320, 640)
WIDTH, H = 1.0, -50.0  # the band width of the gradient model and the softening modulus
PERTURBATION = 1e-3  # relative weakening of the cell [L/2, L/2 + h]
#: "gradient_point": the gradient form with the point plastic strain in the elastic law
#: (``plastic_strain="point"``), for comparison with the default cell mean
MODELS = ("gradient", "gradient_laplacian", "gradient_perturbed", "gradient_point", "local",
          "local_perturbed")


# %% [markdown]
# ## Running a bar step by step
#
# Each step records the end force (the reaction of the prescribed end, named ``end``). A
# step that fails (``gimpx.ConvergenceError``, after the solver's step cuts) ends the run;
# what converged before is kept.

# %%
def run_bar(cells: int, gradient_c: float | None, perturbed: bool = False,
            form: str = "gradient", plastic_strain: str = "cell") -> dict:
    """Run the bar on ``cells`` cells; returns u, |sigma|, the final kappa and the failure."""
    problem = problems.softening_bar_problem(cells, gradient_c=gradient_c, hardening=H,
                                             gradient_form=form, plastic_strain=plastic_strain)
    scene, b = problem.scene, problem.parameters
    if perturbed:
        h = b["length"] / cells
        x = scene.points.x[:, 0]
        cell = (x > 0.5 * b["length"]) & (x < 0.5 * b["length"] + h)
        scene.points.state["sigma_y0"][cell] *= 1.0 - PERTURBATION
    scene.validate()
    solver = Solver(scene)
    u, sigma, failure = [], [], None
    t0 = time.perf_counter()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        try:
            record = solver.advance(float(lam), k)
        except gimpx.ConvergenceError as exc:
            failure = {"step": k, "u": float(lam * b["end_displacement"]), "reason": str(exc)}
            break
        u.append(float(lam * b["end_displacement"]))
        sigma.append(float(-record.reactions["end"][0]))
    p = gathered(solver)  # all the points on rank 0; None on the others: no x, kappa there
    return {"scene": scene, "bar": b, "u": np.array(u), "sigma": np.array(sigma),
            "x": None if p is None else p.x0[:, 0].copy(),
            "kappa": None if p is None else p.state["eq_plastic_strain"].copy(),
            "failure": failure, "iterations": [r.iterations for r in solver.history],
            "time": time.perf_counter() - t0}


# %% [markdown]
# ## Errors
#
# Curve error: max over the steps of |sigma - sigma_exact| (the end force against the closed
# form). Profile error: max over the points of |kappa - kappa_exact| at the last step, over
# the peak of kappa_exact. Zone width: extent of the points with kappa > 0 plus one point
# spacing (h / 4). Post-peak slope: d sigma / d u over the last 5 steps. Observed order
# between grids h and h/2: log2(e_h / e_h/2).

# %%
def measure(run: dict) -> dict:
    b = run["bar"]
    if run["u"].size == 0:
        return {}
    exact = problems.softening_bar_stress(run["u"], b["length"], b["E"], b["sigma_y_weak"],
                                          b["H"], b["w"])
    out = {"curve_error": float(np.abs(run["sigma"] - exact).max())}
    zone = run["x"][run["kappa"] > 0]
    out["zone_width"] = float(np.ptp(zone) + run["scene"].grid.spacing[0] / 4) if zone.size \
        else 0.0
    if run["failure"] is None:
        profile = problems.softening_bar_kappa(run["x"], run["sigma"][-1], b["length"],
                                               b["sigma_y_weak"], b["H"], b["w"])
        out["profile_error"] = float(np.abs(run["kappa"] - profile).max() / profile.max())
        out["post_peak_slope"] = float(np.polyfit(run["u"][-5:], run["sigma"][-5:], 1)[0])
    return out


def orders(values: list[float]) -> list[float]:
    v = np.asarray(values)
    return np.log2(v[:-1] / v[1:]).tolist()


def one_cell_slope(cells: int, length: float = 10.0, E: float = 1000.0) -> float:
    """d sigma / d u of the local bar softening in one cell: 1 / (L/E + h/H)."""
    return 1.0 / (length / E + length / cells / H)


# %% [markdown]
# ## Run, measure, picture

# %%
def main(out: str | Path = "results/softening_bar", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    c = GradientPlasticity.from_band_width(WIDTH, H).c
    results: dict = {"cells": list(GRIDS), "c": c, "band_width": WIDTH, "H": H,
                     "perturbation": PERTURBATION,
                     "exact_post_peak_slope": 1.0 / (10.0 / 1000.0 + WIDTH / H),
                     "one_cell_slope": [one_cell_slope(n) for n in GRIDS]}
    runs: dict = {m: {} for m in MODELS}
    t0 = time.perf_counter()
    for model in MODELS:
        results[model] = {}
        for cells in GRIDS:
            run = run_bar(cells, c if model.startswith("gradient") else None,
                          perturbed=model.endswith("perturbed"),
                          form="laplacian" if model.endswith("laplacian") else "gradient",
                          plastic_strain="point" if model.endswith("point") else "cell")
            runs[model][cells] = run
            if not is_root():
                continue
            entry = {"time": run["time"], "steps_converged": int(run["u"].size),
                     "failure": run["failure"], "u": run["u"].tolist(),
                     "sigma": run["sigma"].tolist(), "iterations": run["iterations"],
                     **measure(run)}
            results[model][str(cells)] = entry
            failed = "" if run["failure"] is None else \
                f", fails at step {run['failure']['step']} (u = {run['failure']['u']:.4g})"
            print(f"{model:18s} {cells:4d} cells: {run['u'].size} steps{failed}, plastic zone "
                  f"{entry.get('zone_width', 0):.3f}, curve error "
                  f"{entry.get('curve_error', np.nan):.2e}, {run['time']:.1f} s")
    if not is_root():
        return {}
    g = results["gradient"]
    for model in ("gradient", "gradient_laplacian"):
        for key in ("curve_error", "profile_error"):
            values = [results[model][str(n)][key] for n in GRIDS]
            name = f"{key}_orders" if model == "gradient" else f"{key}_orders_laplacian"
            results[name] = orders(values)
            print(f"{model} {key}: {np.round(values, 6).tolist()}, orders "
                  f"{np.round(results[name], 2).tolist()}")
    results["gradient_perturbation_effect"] = [
        float(np.abs(np.array(results["gradient_perturbed"][str(n)]["sigma"])
                     - np.array(g[str(n)]["sigma"])).max()) for n in GRIDS]
    print("gradient: max |sigma(perturbed) - sigma| per grid",
          np.round(results["gradient_perturbation_effect"], 6).tolist())
    results["time"] = time.perf_counter() - t0
    _figure(runs, results, out / "gradient_softening_bar.png")
    save_results(out, "softening_bar", results)
    write_result(out, key_numbers(results), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "gradient_softening_bar.png", Path(images))
    return results


def key_numbers(results: dict) -> dict:
    """The numbers the documentation quotes (results/softening_bar/result.json): per model and
    grid the curve and profile errors (as fractions of sigma_y_weak = 0.9 and of the peak of
    kappa), the post-peak slope and the width w_eff of a zone with that slope
    (1/slope = L/E + w_eff/H), the plastic zone's width, where a run failed, the largest
    Newton iteration count and the run time; the observed orders, the effect of the 0.1 %
    perturbation and the time of all runs."""
    sigma_y_weak = 0.9
    out: dict = {"demo": "softening_bar",
                 **{k: results[k] for k in ("cells", "c", "band_width", "H", "perturbation",
                                            "exact_post_peak_slope", "one_cell_slope")},
                 "sigma_y_weak": sigma_y_weak, "models": {}}
    for model in MODELS:
        out["models"][model] = {}
        for cells in GRIDS:
            r = results[model][str(cells)]
            entry = {k: r[k] for k in ("curve_error", "profile_error", "post_peak_slope",
                                       "zone_width") if k in r}
            if "curve_error" in entry:
                entry["curve_error_over_sigma_y_weak"] = entry["curve_error"] / sigma_y_weak
            if "post_peak_slope" in entry:  # 1/slope = L/E + w_eff/H: the zone's apparent width
                entry["effective_width"] = H * (1.0 / entry["post_peak_slope"] - 10.0 / 1000.0)
            failure = r["failure"]
            entry.update({"steps_converged": r["steps_converged"],
                          "failure": None if failure is None
                          else {"step": failure["step"], "u": failure["u"]},
                          "max_newton_iterations": max(r["iterations"], default=None),
                          "time_s": r["time"]})
            out["models"][model][str(cells)] = entry
    for key in ("curve_error_orders", "profile_error_orders", "curve_error_orders_laplacian",
                "profile_error_orders_laplacian", "gradient_perturbation_effect"):
        out[key] = results[key]
    out["time_s"] = results["time"]
    return out


def _figure(runs: dict, results: dict, path: Path) -> None:
    b = runs["gradient"][GRIDS[0]]["bar"]
    L, E = b["length"], b["E"]
    u_fine = np.linspace(0.0, b["end_displacement"], 400)
    exact = problems.softening_bar_stress(u_fine, L, E, b["sigma_y_weak"], b["H"], b["w"])
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(GRIDS)))
    (a0, a1, a2), (a3, a4, a5) = axes
    sigma_p = b["sigma_y_weak"] * (1.0 - PERTURBATION)
    for cells, color in zip(GRIDS, colors, strict=True):
        run = runs["gradient"][cells]
        a0.plot(run["u"] * 1e3, run["sigma"], "o", ms=4, color=color, label=f"{cells} cells")
        rp = runs["gradient_perturbed"][cells]
        a0.plot(rp["u"] * 1e3, rp["sigma"], "+", ms=7, color=color)
        order = np.argsort(run["x"])
        a1.plot(run["x"][order], run["kappa"][order] * 1e3, "-", color=color,
                label=f"{cells} cells")
        rl = runs["local_perturbed"][cells]
        label = f"{cells} cells, perturbed"
        if rl["failure"] is not None:
            label += f" (fails at step {rl['failure']['step']})"
            a3.axvline(rl["failure"]["u"] * 1e3, color=color, lw=0.8, ls=":")
        a3.plot(rl["u"] * 1e3, rl["sigma"], "o", ms=3, color=color, label=label)
        s = np.linspace(sigma_p, 0.5, 50)  # the one-cell branch of the local model
        a3.plot((s * L / E + L / cells * (s - sigma_p) / H) * 1e3, s, "--", color=color, lw=1)
    ru = runs["local"][GRIDS[-1]]
    a3.plot(ru["u"] * 1e3, ru["sigma"], "s", ms=4, mfc="none", color="gray",
            label="not perturbed (all grids alike)")
    for ax in (a0, a3):
        ax.plot(u_fine * 1e3, exact, "k-", lw=1, label="closed form (zone width w)")
        ax.set_xlabel("end shortening u (1e-3)")
        ax.set_ylabel("|sigma|")
        ax.set_ylim(0.4, 0.95)
        ax.set_xlim(6, 12.7)
        ax.legend(fontsize=7, loc="lower left")
    a0.set_title("gradient model (+: 0.1 % perturbed cell)")
    a3.set_title("local model (--: one-cell branch, snaps back; dotted: failed step)")
    sigma_end = runs["gradient"][GRIDS[-1]]["sigma"][-1]
    x = np.linspace(L / 2 - 1, L / 2 + 1, 400)
    a1.plot(x, problems.softening_bar_kappa(x, sigma_end, L, b["sigma_y_weak"], b["H"],
                                            b["w"]) * 1e3, "k--", lw=1,
            label="A (1 + cos 2 pi x / w)")
    order = np.argsort(ru["x"])
    a1.plot(ru["x"][order], ru["kappa"][order] * 1e3, ":", color="gray",
            label="local, not perturbed")
    a1.set_xlim(L / 2 - 1, L / 2 + 1)
    a1.set_xlabel("x")
    a1.set_ylabel("kappa (1e-3)")
    a1.legend(fontsize=7)
    a1.set_title(f"kappa at u = {b['end_displacement'] * 1e3:g}e-3")
    h = L / np.array(GRIDS)
    g = results["gradient"]
    a2.loglog(h, [g[str(n)]["curve_error"] for n in GRIDS], "o-", label="curve, gradient form")
    a2.loglog(h, [g[str(n)]["profile_error"] for n in GRIDS], "s-", label="profile, gradient form")
    gl = results["gradient_laplacian"]
    a2.loglog(h, [gl[str(n)]["curve_error"] for n in GRIDS], "o--", label="curve, Laplacian form")
    a2.loglog(h, [gl[str(n)]["profile_error"] for n in GRIDS], "s--",
              label="profile, Laplacian form")
    a2.loglog(h, (h / h[-1]) ** 2 * gl[str(GRIDS[-1])]["curve_error"], "k:", label="order 2")
    a2.set_xlabel("cell size h")
    a2.set_ylabel("error")
    a2.set_title("gradient model: errors under refinement")
    a2.legend(fontsize=7)
    a4.plot(h, [g[str(n)]["zone_width"] for n in GRIDS], "o-", label="gradient")
    a4.plot(h, [results["gradient_perturbed"][str(n)]["zone_width"] for n in GRIDS], "+--",
            ms=9, label="gradient, perturbed")
    a4.plot(h, h, "s-", label="local, perturbed: one cell (h), the branch it cannot follow")
    a4.axhline(b["w"], color="k", lw=0.8)
    a4.set_xscale("log")
    a4.set_yscale("log")
    a4.set_xlabel("cell size h")
    a4.set_ylabel("width of the softening zone")
    a4.set_title("softening zone (kappa > 0)")
    a4.legend(fontsize=7)
    a5.plot(h, [g[str(n)]["post_peak_slope"] for n in GRIDS], "o-", label="gradient (computed)")
    a5.plot(h, results["one_cell_slope"], "s-", label="local, one cell: 1/(L/E + h/H)")
    a5.axhline(results["exact_post_peak_slope"], color="k", lw=0.8,
               label="1/(L/E + w/H)")
    a5.axhline(0.0, color="gray", lw=0.5)
    a5.set_xscale("log")
    a5.set_xlabel("cell size h")
    a5.set_ylabel("post-peak d sigma / d u")
    a5.set_title("post-peak slope (> 0: snap-back)")
    a5.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
