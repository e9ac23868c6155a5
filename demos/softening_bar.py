# %% [markdown]
# # A softening bar: gradient plasticity is mesh objective, the local model is not
#
# A bar of length L = 10 (uniaxial stress, E = 1000) is fixed at x = 0 and shortened by a
# prescribed end displacement u at x = L. A weak zone of width w = 1 in the middle yields at
# sigma_y = 0.9 (elsewhere 1.0) and softens linearly with H = -50
# (:func:`gimpx.problems.softening_bar_problem`), 4 points per cell, 25 load steps to
# u = 0.0125.
#
# **Gradient plasticity** in its micromorphic form (docs/gradient_plasticity.md): the local
# multiplier kappa of each point's return map is tied to a nonlocal kappa_bar on a C1 Hermite
# field by the coupling modulus H_chi (default 10 |H| = 500), and kappa_bar obeys the
# micro-force balance c kappa_bar'' = H_chi (kappa_bar - kappa). In a bar of uniform stress
# the plastic zone |xi| < a (xi = x - centre) has (:meth:`GradientPlasticity.zone`)
#
#     k^2 = -H H_chi / (c (H + H_chi)),   theta = k a = pi - arctan(sqrt(-H / (H + H_chi))),
#     kappa(x) = (sigma - 0.9) / H (1 + cos(k xi) / |cos theta|),
#     u = sigma L / E + W (sigma - 0.9) / H,   W = 2 (theta - tan theta) / k,
#
# (:func:`gimpx.problems.softening_bar_kappa`, :func:`gimpx.problems.softening_bar_stress`,
# :meth:`GradientPlasticity.effective_width`). With c from
# ``GradientPlasticity.from_band_width(1.0, -50)`` the zone 2a is exactly the weak zone; the
# same closed form holds on every grid, so the curves must converge to it. The demo runs it
# on 4 grids, with the weak zone shifted off the grid (``OFFSET``), with moving points, and
# records each step's Kuhn-Tucker report (f <= 0 at the points that did not flow, Delta kappa
# >= 0, f = 0 where they flowed, the residual of the micro-force balance).
#
# **The local model** (no gradient term) has no length scale. In the symmetric bar every point
# of the weak zone has the same stress, and Newton follows the branch on which the whole weak
# zone softens uniformly: its width is that of the imperfection. That branch is unstable: a
# perturbation shows it: the cell [L/2, L/2 + h] made 0.1 % weaker (``PERTURBATION``) takes
# all the softening, so the zone is one cell and
#
#     u = sigma L / E + h (sigma - sigma_p) / H,           d sigma / d u = 1 / (L/E + h/H),
#
# which depends on h and, for h < L |H| / E = 0.5, snaps back (u falls with sigma): a
# prescribed end displacement cannot follow it, and Newton fails just past the peak on every
# grid. The gradient model with the same perturbation keeps its zone.
# (``demos/softening_bar_local.py`` follows the local pathology on coarser grids where it
# does not snap back.)

# %%
"""Softening bar: gradient plasticity against the closed form on 4 grids (aligned and
shifted weak zone, fixed and moving points, Kuhn-Tucker per step), the local model's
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
from gimpx.gradient import MODULUS_FACTOR, GradientPlasticity  # noqa: E402
from gimpx.problems import (  # noqa: E402
    gathered,
    is_root,
    prepare,
    provenance,
    save_results,
    write_result,
)
from gimpx.solver import Solver  # noqa: E402

GRIDS = (40, 80, 160, 320)
WIDTH, H = 1.0, -50.0  # the plastic zone 2a of the gradient model and the softening modulus
PERTURBATION = 1e-3  # relative weakening of the cell [L/2, L/2 + h]
#: the weak zone's shift from the middle of the bar in "gradient_offset": 0.4, 0.8, 1.6, 3.2
#: cells and never a multiple of the point spacing h / 4 on the 4 grids
OFFSET = 0.1
#: "gradient_offset": the weak zone shifted by OFFSET; "gradient_moving": the points move
#: (updated Lagrangian, the grid reset every step)
MODELS = ("gradient", "gradient_offset", "gradient_moving", "gradient_perturbed", "local",
          "local_perturbed")
KUHN_TUCKER = ("max_yield_elastic", "min_increment", "max_consistency", "balance",
               "plastic_points")


# %% [markdown]
# ## Running a bar step by step
#
# Each step records the end force (the reaction of the prescribed end, named ``end``) and,
# with the gradient model, the term's Kuhn-Tucker report (``record.terms``, also in
# summary.json). A step that fails (``gimpx.ConvergenceError``, after the solver's step cuts)
# ends the run; what converged before is kept.

# %%
def run_bar(cells: int, gradient: bool, perturbed: bool = False, offset: float = 0.0,
            move_points: bool = False) -> dict:
    """Run the bar on ``cells`` cells; returns u, |sigma|, the final kappa, the Kuhn-Tucker
    reports and the failure."""
    problem = problems.softening_bar_problem(cells, gradient=gradient, hardening=H,
                                             weak_width=WIDTH, offset=offset,
                                             move_points=move_points)
    scene, b = problem.scene, problem.parameters
    if perturbed:
        h = b["length"] / cells
        x = scene.points.x[:, 0]
        cell = (x > b["centre"]) & (x < b["centre"] + h)
        scene.points.state["sigma_y0"][cell] *= 1.0 - PERTURBATION
    scene.validate()
    solver = Solver(scene)
    u, sigma, failure = [], [], None
    reports: dict[str, list] = {k: [] for k in KUHN_TUCKER}
    t0 = time.perf_counter()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        try:
            record = solver.advance(float(lam), k)
        except gimpx.ConvergenceError as exc:
            failure = {"step": k, "u": float(lam * b["end_displacement"]), "reason": str(exc)}
            break
        u.append(float(lam * b["end_displacement"]))
        sigma.append(float(-record.reactions["end"][0]))
        report = record.terms.get("gradient_plasticity")
        if report is not None:
            for key in KUHN_TUCKER:  # -inf (no point stayed elastic) is stored as None
                value = float(report[key])
                reports[key].append(value if np.isfinite(value) else None)
    p = gathered(solver)  # all the points on rank 0; None on the others: no x, kappa there
    return {"scene": scene, "bar": b, "u": np.array(u), "sigma": np.array(sigma),
            "x": None if p is None else p.x0[:, 0].copy(),
            "kappa": None if p is None else p.state["eq_plastic_strain"].copy(),
            "failure": failure, "iterations": [r.iterations for r in solver.history],
            "kuhn_tucker": reports if gradient else None,
            "time": time.perf_counter() - t0}


# %% [markdown]
# ## Errors
#
# Curve error: max over the steps of |sigma - sigma_exact| (the end force against the closed
# form). Profile error: max over the points of |kappa - kappa_exact| at the last step, over
# the peak of kappa_exact. Zone width: extent of the points with kappa > 0 plus one point
# spacing (h / 4), against 2a = w. Post-peak slope: d sigma / d u over the last 5 steps,
# against 1 / (L/E + W/H). Observed order between grids h and h/2: log2(e_h / e_h/2).

# %%
def zone_of(b: dict) -> tuple[float, float]:
    """(k, theta) of the bar's gradient zone, with the default coupling modulus."""
    c = GradientPlasticity.from_band_width(WIDTH, b["H"]).c
    return GradientPlasticity.zone(c, b["H"], MODULUS_FACTOR * -b["H"])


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
        out["post_peak_slope"] = float(np.polyfit(run["u"][-5:], run["sigma"][-5:], 1)[0])
        if run["kuhn_tucker"] is not None:
            k, theta = zone_of(b)
            profile = problems.softening_bar_kappa(run["x"], run["sigma"][-1], b["centre"],
                                                   b["sigma_y_weak"], b["H"], k, theta)
            out["profile_error"] = float(np.abs(run["kappa"] - profile).max() / profile.max())
    if run["kuhn_tucker"] is not None:
        kt = run["kuhn_tucker"]
        elastic = [v for v in kt["max_yield_elastic"] if v is not None]
        out["kuhn_tucker"] = {"max_yield_elastic": max(elastic, default=None),
                              "min_increment": min(kt["min_increment"]),
                              "max_consistency": max(kt["max_consistency"]),
                              "max_balance": max(kt["balance"]),
                              "max_plastic_points": max(kt["plastic_points"])}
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
         images: str | Path | None = None, grids=GRIDS) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    term = GradientPlasticity.from_band_width(WIDTH, H)
    k, theta = GradientPlasticity.zone(term.c, H, MODULUS_FACTOR * -H)
    results: dict = {"cells": list(grids), "c": term.c, "modulus": MODULUS_FACTOR * -H,
                     "band_width": WIDTH, "H": H, "offset": OFFSET,
                     "perturbation": PERTURBATION, "zone_k": k, "zone_theta": theta,
                     "zone_width_exact": term.band_width(H),
                     "effective_width": term.effective_width(H),
                     "exact_post_peak_slope": 1.0 / (10.0 / 1000.0 + term.effective_width(H) / H),
                     "one_cell_slope": [one_cell_slope(n) for n in grids]}
    runs: dict = {m: {} for m in MODELS}
    t0 = time.perf_counter()
    for model in MODELS:
        results[model] = {}
        for cells in grids:
            run = run_bar(cells, model.startswith("gradient"),
                          perturbed=model.endswith("perturbed"),
                          offset=OFFSET if model.endswith("offset") else 0.0,
                          move_points=model.endswith("moving"))
            runs[model][cells] = run
            if not is_root():
                continue
            entry = {"time": run["time"], "steps_converged": int(run["u"].size),
                     "failure": run["failure"], "u": run["u"].tolist(),
                     "sigma": run["sigma"].tolist(), "iterations": run["iterations"],
                     "kuhn_tucker_per_step": run["kuhn_tucker"], **measure(run)}
            results[model][str(cells)] = entry
            failed = "" if run["failure"] is None else \
                f", fails at step {run['failure']['step']} (u = {run['failure']['u']:.4g})"
            print(f"{model:18s} {cells:4d} cells: {run['u'].size} steps{failed}, plastic zone "
                  f"{entry.get('zone_width', 0):.3f}, curve error "
                  f"{entry.get('curve_error', np.nan):.2e}, {run['time']:.1f} s", flush=True)
    if not is_root():
        return {}
    g = results["gradient"]
    for model in ("gradient", "gradient_offset"):
        for key in ("curve_error", "profile_error"):
            values = [results[model][str(n)][key] for n in grids]
            name = f"{key}_orders" if model == "gradient" else f"{key}_orders_offset"
            results[name] = orders(values)
            print(f"{model} {key}: {np.array(values).round(6).tolist()}, orders "
                  f"{np.round(results[name], 2).tolist()}")

    def difference(model: str) -> list[float]:  # max |sigma(model) - sigma(gradient)| per grid
        return [float(np.abs(np.array(results[model][str(n)]["sigma"])
                             - np.array(g[str(n)]["sigma"])).max()) for n in grids]

    for model in ("gradient_perturbed", "gradient_offset", "gradient_moving"):
        results[f"{model}_effect"] = difference(model)
        print(f"max |sigma({model}) - sigma(gradient)| per grid",
              np.round(results[f"{model}_effect"], 6).tolist())
    results["time"] = time.perf_counter() - t0
    _figure(runs, results, out / "gradient_softening_bar.png", grids)
    save_results(out, "softening_bar", results)
    write_result(out, key_numbers(results, grids), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "gradient_softening_bar.png", Path(images))
    return results


def key_numbers(results: dict, grids=GRIDS) -> dict:
    """The numbers the documentation quotes (results/softening_bar/result.json): per model and
    grid the curve and profile errors (as fractions of sigma_y_weak = 0.9 and of the peak of
    kappa), the post-peak slope and the width W of a zone with that slope
    (1/slope = L/E + W/H), the plastic zone's width, the worst of the Kuhn-Tucker reports
    over the steps, where a run failed, the largest Newton iteration count and the run time;
    the observed orders, the effects of the perturbation, the offset and moving points, and
    the time of all runs."""
    sigma_y_weak = 0.9
    out: dict = {"demo": "softening_bar",
                 **{k: results[k] for k in ("cells", "c", "modulus", "band_width", "H",
                                            "offset", "perturbation", "zone_k", "zone_theta",
                                            "zone_width_exact", "effective_width",
                                            "exact_post_peak_slope", "one_cell_slope")},
                 "sigma_y_weak": sigma_y_weak, "models": {}}
    for model in MODELS:
        out["models"][model] = {}
        for cells in grids:
            r = results[model][str(cells)]
            entry = {k: r[k] for k in ("curve_error", "profile_error", "post_peak_slope",
                                       "zone_width", "kuhn_tucker") if k in r}
            if "curve_error" in entry:
                entry["curve_error_over_sigma_y_weak"] = entry["curve_error"] / sigma_y_weak
            if "post_peak_slope" in entry:  # 1/slope = L/E + W/H: the zone's apparent width
                entry["effective_width"] = H * (1.0 / entry["post_peak_slope"] - 10.0 / 1000.0)
            failure = r["failure"]
            entry.update({"steps_converged": r["steps_converged"],
                          "failure": None if failure is None
                          else {"step": failure["step"], "u": failure["u"]},
                          "max_newton_iterations": max(r["iterations"], default=None),
                          "time_s": r["time"]})
            out["models"][model][str(cells)] = entry
    for key in ("curve_error_orders", "profile_error_orders", "curve_error_orders_offset",
                "profile_error_orders_offset", "gradient_perturbed_effect",
                "gradient_offset_effect", "gradient_moving_effect"):
        out[key] = results[key]
    out["time_s"] = results["time"]
    return out


def _figure(runs: dict, results: dict, path: Path, grids) -> None:
    b = runs["gradient"][grids[0]]["bar"]
    L, E = b["length"], b["E"]
    u_fine = np.linspace(0.0, b["end_displacement"], 400)
    exact = problems.softening_bar_stress(u_fine, L, E, b["sigma_y_weak"], b["H"], b["w"])
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(grids)))
    (a0, a1, a2), (a3, a4, a5) = axes
    sigma_p = b["sigma_y_weak"] * (1.0 - PERTURBATION)
    for cells, color in zip(grids, colors, strict=True):
        run = runs["gradient"][cells]
        a0.plot(run["u"] * 1e3, run["sigma"], "o", ms=4, color=color, label=f"{cells} cells")
        rp = runs["gradient_perturbed"][cells]
        a0.plot(rp["u"] * 1e3, rp["sigma"], "+", ms=7, color=color)
        order = np.argsort(run["x"])
        a1.plot(run["x"][order] - b["centre"], run["kappa"][order] * 1e3, "-", color=color,
                label=f"{cells} cells")
        ro = runs["gradient_offset"][cells]
        order = np.argsort(ro["x"])
        a1.plot(ro["x"][order] - ro["bar"]["centre"], ro["kappa"][order] * 1e3, ":",
                color=color)
        rl = runs["local_perturbed"][cells]
        label = f"{cells} cells, perturbed"
        if rl["failure"] is not None:
            label += f" (fails at step {rl['failure']['step']})"
            a3.axvline(rl["failure"]["u"] * 1e3, color=color, lw=0.8, ls=":")
        a3.plot(rl["u"] * 1e3, rl["sigma"], "o", ms=3, color=color, label=label)
        s = np.linspace(sigma_p, 0.5, 50)  # the one-cell branch of the local model
        a3.plot((s * L / E + L / cells * (s - sigma_p) / H) * 1e3, s, "--", color=color, lw=1)
        kt = run["kuhn_tucker"]
        steps = np.arange(1, len(kt["max_yield_elastic"]) + 1)
        a4.plot(steps, np.maximum(np.abs(kt["max_consistency"]), 1e-17), "o-", ms=3,
                color=color, label=f"{cells}: max |f| / sigma_y (flowed)")
        a4.plot(steps, np.maximum(kt["balance"], 1e-17), "s--", ms=3, mfc="none",
                color=color)
    ru = runs["local"][grids[-1]]
    a3.plot(ru["u"] * 1e3, ru["sigma"], "s", ms=4, mfc="none", color="gray",
            label="not perturbed (all grids alike)")
    local_exact = problems.softening_bar_stress(u_fine, L, E, b["sigma_y_weak"], b["H"], WIDTH)
    a0.plot(u_fine * 1e3, exact, "k-", lw=1, label="closed form (W = effective width)")
    a3.plot(u_fine * 1e3, local_exact, "k-", lw=1, label="uniform weak zone (width w)")
    for ax in (a0, a3):
        ax.set_xlabel("end shortening u (1e-3)")
        ax.set_ylabel("|sigma|")
        ax.set_ylim(0.4, 0.95)
        ax.set_xlim(6, 12.7)
        ax.legend(fontsize=7, loc="lower left")
    a0.set_title("gradient model (+: 0.1 % perturbed cell)")
    a3.set_title("local model (--: one-cell branch, snaps back; dotted: failed step)")
    sigma_end = runs["gradient"][grids[-1]]["sigma"][-1]
    xi = np.linspace(-1, 1, 400)
    a1.plot(xi, problems.softening_bar_kappa(xi, sigma_end, 0.0, b["sigma_y_weak"], b["H"],
                                             results["zone_k"], results["zone_theta"]) * 1e3,
            "k--", lw=1, label="closed form")
    a1.set_xlim(-1, 1)
    a1.set_xlabel("x - centre (dotted: weak zone shifted by the offset)")
    a1.set_ylabel("kappa (1e-3)")
    a1.legend(fontsize=7)
    a1.set_title(f"kappa at u = {b['end_displacement'] * 1e3:g}e-3")
    h = L / np.array(grids)
    g, go = results["gradient"], results["gradient_offset"]
    a2.loglog(h, [g[str(n)]["curve_error"] for n in grids], "o-", label="curve")
    a2.loglog(h, [g[str(n)]["profile_error"] for n in grids], "s-", label="profile")
    a2.loglog(h, [go[str(n)]["curve_error"] for n in grids], "o:", label="curve, offset")
    a2.loglog(h, [go[str(n)]["profile_error"] for n in grids], "s:", label="profile, offset")
    a2.loglog(h, (h / h[-1]) ** 2 * g[str(grids[-1])]["curve_error"], "k:", label="order 2")
    a2.set_xlabel("cell size h")
    a2.set_ylabel("error")
    a2.set_title("gradient model: errors under refinement")
    a2.legend(fontsize=7)
    a4.set_yscale("log")
    a4.set_xlabel("load step")
    a4.set_title("Kuhn-Tucker per step (o: max |f| where it flowed, s: balance)")
    a4.legend(fontsize=7)
    a5.plot(h, [g[str(n)]["post_peak_slope"] for n in grids], "o-", label="gradient (computed)")
    a5.plot(h, results["one_cell_slope"], "s-", label="local, one cell: 1/(L/E + h/H)")
    a5.axhline(results["exact_post_peak_slope"], color="k", lw=0.8, label="1/(L/E + W/H)")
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
