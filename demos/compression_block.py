# %% [markdown]
# # Plane-strain compression of a von Mises block between smooth platens
#
# A block of width W and height H rests on a smooth base (roller on the bottom grid plane,
# u_y = 0) against a smooth symmetry plane (roller on the left grid plane, u_x = 0); a smooth
# rigid platen pushes its top down (u_y = -delta prescribed on the top grid plane, u_x free) and
# the right side is free. The block fills whole cells and the grid ends at the block, so the
# top plane is a grid plane that the particle domains touch. Without gravity the exact
# solution is homogeneous: sigma_xx = sigma_xy = 0, eps_zz = 0 (plane strain).
#
# **Elastic branch and first yield.** With sigma_xx = 0 and eps_zz = 0, Hooke's law gives
# sigma_zz = nu sigma_yy and eps_yy = (1 - nu^2) sigma_yy / E. The von Mises stress of
# (0, sigma_yy, nu sigma_yy) is sqrt(sxx^2 + syy^2 + szz^2 - sxx syy - syy szz - szz sxx)
# = |sigma_yy| sqrt(1 - nu + nu^2), so the block first yields at
#
#     |sigma_yy| = sigma_y / sqrt(1 - nu + nu^2),
#     delta_y = H (1 - nu^2) sigma_y / (E sqrt(1 - nu + nu^2)).
#
# **Perfectly plastic limit.** Past first yield sigma_zz is no longer nu sigma_yy: the plastic
# strain rate is deviatoric and eps_zz = 0 forces eps_zz^e = -eps_zz^p, which drives
# sigma_zz towards (sigma_xx + sigma_yy)/2 (where s_zz = 0 and no more plastic eps_zz is made).
# There the von Mises condition reads |sigma_yy| sqrt(1 - 1/2 + 1/4) = sigma_y:
#
#     |sigma_yy| -> 2 sigma_y / sqrt(3)   (the plane-strain limit, 2 c_u with c_u = sigma_y/sqrt 3).
#
# The approach is geometric in the plastic strain (the error falls from 4.4e-3 at 2 delta_y to
# 1.6e-6 at 8 delta_y and 8.5e-10 at 16 delta_y here), and the backward-Euler return has the same
# fixed point, so a few tens of delta_y suffice.
#
# **Linear hardening.** With sigma_y(a) = sigma_y0 + H a the plastic branch tends to a ray on
# which the stress rate (0, S_yy, S_zz) is constant. On it the flow direction n = dev S/|dev S|
# is fixed, consistency gives |dev S| = sqrt(2/3) H per unit a, and eps_zz = 0 gives
# S_zz - nu S_yy = -E sqrt(3/2) n_zz. With r = S_zz / S_yy these give
#
#     r = (E + 2 nu H) / (2 (E + H)),
#     d sigma_yy / d eps_yy -> 1 / [ (1 - nu r) / E + (2 - r) / (2 H) ],
#
# which tends to E/(1 - nu^2) for H -> inf and to 4H/3 for H -> 0. In 1D (uniaxial stress) the
# plastic slope is E H / (E + H) from first yield on.
#
# **Why E/sigma_y = 1e8.** The solver moves the particles and updates their volumes
# (v = det F v0) also at small strain. These are geometric terms of the order of the strain:
# the reaction is sigma_yy times the current volume of the top row over the cell height
# (det F instead of 1), and the constant uGIMP domains overlap by the vertical strain. With
# sigma_y / E = 1e-8 the strains stay below 5e-7 and the check is of the plasticity alone to
# 1e-6; the run with sigma_y / E = 1e-3 shows the size of those terms at 5 % strain.

# %%
"""Plane-strain compression of a von Mises block: first yield, limit 2 sigma_y/sqrt 3, hardening."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    compression_block,
    first_yield_stress,
    hardening_bar,
    hardening_slope,
    is_root,
    limit_stress,
    measure_block,
    prepare,
    provenance,
    run_block,
    save_results,
    uniaxial_hardening_slope,
    write_result,
)
from gimpx.solver import convergence_rate  # noqa: E402

# The closed forms, the scenes and the measurements are in gimpx.problems (compression_block,
# hardening_bar, run_block, measure_block), where the tests use them too.

# %% [markdown]
# ## Run, measure, picture

# %%
def main(out: str | Path = "results/compression_block", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {"first_yield_stress": first_yield_stress(1.0, 0.3),
                     "limit_stress": limit_stress(1.0)}
    curves = {}
    for label, scheme, E in (("mpm", "mpm", 1e8), ("ugimp", "ugimp", 1e8),
                             ("mpm_E1e3", "mpm", 1e3), ("ugimp_E1e3", "ugimp", 1e3)):
        problem = compression_block(scheme, E=E)
        _, rows = run_block(problem)
        if not is_root():
            continue
        results[label] = measure_block(problem, rows)
        curves[label] = rows
        r = results[label]
        # Newton iterates after the first solve (the first entry is the imbalance before the
        # prescribed increment), on plastic steps with three residuals above round-off
        plastic = [res[1:] for f, res in zip(rows["factor"], rows["residuals"], strict=True)
                   if f > 1.0 + 1e-6 and len([x for x in res[1:] if x > 1e-13]) >= 3]
        r["newton_rates"] = [convergence_rate(res) for res in plastic]
        print(f"{label:11s} first yield: eps_p {r['first_yield_bracket']}, reaction "
              f"{r['first_yield_reaction_error']:+.1e}, particles "
              f"{r['first_yield_particle_error']:+.1e}, delta_y "
              f"{r['first_yield_displacement_error']:+.1e} | limit at {r['limit_factor']:g} "
              f"delta_y: reaction {r['limit_reaction_error']:+.1e}, particles "
              f"{r['limit_particle_error']:+.1e}, spread {r['limit_particle_spread']:.1e} | "
              f"Newton order {min(r['newton_rates']):.2f}-{max(r['newton_rates']):.2f}")

    # linear hardening H = E / 10: the slope of the last steps against the ray
    E, nu, H = 1e8, 0.3, 1e7
    problem = compression_block("mpm", E=E, nu=nu, hardening=H, factors=np.arange(1.0, 31.0))
    _, rows = run_block(problem)
    bar = hardening_bar(E=E, hardening=H)
    bar_solver = bar.run()
    if not is_root():
        return {}
    d = np.array(rows["factor"]) * problem.parameters["delta_y"]
    slopes = np.diff(rows["syy_mean"]) / np.diff(d)
    slopes_r = np.diff(rows["reaction_stress"]) / np.diff(d)
    exact = hardening_slope(E, nu, H)
    results["hardening"] = {"H_over_E": H / E, "slope_exact": exact,
                            "slope_particles_error": float(slopes[-1] / exact - 1.0),
                            "slope_reaction_error": float(slopes_r[-1] / exact - 1.0),
                            "slope_error_by_step": (slopes / exact - 1.0).tolist()}
    curves["hardening"] = rows
    force = [rec.reactions["end"][0] for rec in bar_solver.history]
    u = bar.loading.factors() * 1.0 / E
    bar_slope = np.diff(force[1:]) / np.diff(u[1:])  # steps past yield (factor >= 1)
    results["bar_hardening"] = {
        "slope_exact": uniaxial_hardening_slope(E, H),
        "slope_error": float(np.max(np.abs(bar_slope / uniaxial_hardening_slope(E, H) - 1)))}
    print(f"hardening H = E/10: plane-strain slope error (last step) particles "
          f"{results['hardening']['slope_particles_error']:+.1e}, reaction "
          f"{results['hardening']['slope_reaction_error']:+.1e}; 1D bar slope error "
          f"{results['bar_hardening']['slope_error']:.1e}")

    _figure(curves, results, out / "plasticity_compression.png")
    save_results(out, "compression_block", results)
    write_result(out, key_numbers(results, curves), started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "plasticity_compression.png", Path(images))
    return results


def key_numbers(results: dict, curves: dict) -> dict:
    """The numbers the documentation quotes (results/compression_block/result.json): per run
    the relative errors of first yield and of the limit, the particle spread, the Newton
    orders, the residuals of the first plastic step, the approach of the particle stress to
    the limit at 2, 8 and 16 delta_y; the hardening slopes."""
    s_lim = results["limit_stress"]
    out: dict = {"demo": "compression_block",
                 "first_yield_stress": results["first_yield_stress"], "limit_stress": s_lim,
                 "runs": {}}
    for label in ("mpm", "ugimp", "mpm_E1e3", "ugimp_E1e3"):
        r, c = results[label], curves[label]
        f = np.array(c["factor"])
        first_plastic = int(np.argmax(f > 1.0 + 1e-6))
        approach = {f"{k:g}": float(abs(c["syy_mean"][int(np.argmin(np.abs(f - k)))] / s_lim
                                        - 1.0)) for k in (2.0, 8.0, 16.0)}
        out["runs"][label] = {
            **{k: v for k, v in r.items() if k != "newton_rates"},
            "newton_rate_range": [min(r["newton_rates"]), max(r["newton_rates"])],
            "first_plastic_step": {"factors": [float(f[first_plastic - 1]),
                                               float(f[first_plastic])],
                                   "residuals": c["residuals"][first_plastic][1:]},
            "limit_approach_particles": approach}
    out["hardening"] = {k: v for k, v in results["hardening"].items()
                        if k != "slope_error_by_step"}
    out["bar_hardening"] = results["bar_hardening"]
    return out


def _figure(curves: dict, results: dict, path: Path) -> None:
    s_fy, s_lim = results["first_yield_stress"], results["limit_stress"]
    fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(15, 4.3))
    for label, style in (("mpm", "o-"), ("ugimp", "s--"), ("mpm_E1e3", "^:"),
                         ("ugimp_E1e3", "v:")):
        c = curves[label]
        ax0.plot([0.0] + c["factor"], [0.0] + c["reaction_stress"], style, ms=4,
                 label=f"{label} (reaction / W)")
    ax0.axhline(s_lim, color="k", lw=0.8)
    ax0.axhline(s_fy, color="k", lw=0.8, ls="--")
    ax0.text(3.0, s_lim + 0.01, "2 sigma_y / sqrt 3")
    ax0.text(3.0, s_fy - 0.05, "sigma_y / sqrt(1 - nu + nu^2)")
    ax0.set_xlim(0, 8)
    ax0.set_ylim(0, 1.3)
    ax0.set_xlabel("platen displacement / delta_y")
    ax0.set_ylabel("|sigma_yy| / sigma_y")
    ax0.set_title("perfect plasticity, nu = 0.3")
    ax0.legend(fontsize=7, loc="lower right")
    for label, style in (("mpm", "o-"), ("ugimp", "s--"), ("mpm_E1e3", "^:")):
        c = curves[label]
        f = np.array(c["factor"])
        plastic = f > 1.0 + 1e-8
        err = np.abs(np.array(c["syy_mean"])[plastic] / s_lim - 1.0)
        ax1.semilogy(f[plastic], np.maximum(err, 1e-16), style, ms=4, label=f"{label} particles")
        err_r = np.abs(np.array(c["reaction_stress"])[plastic] / s_lim - 1.0)
        ax1.semilogy(f[plastic], np.maximum(err_r, 1e-16), style, ms=2, alpha=0.5,
                     label=f"{label} reaction")
    ax1.axhline(1e-6, color="k", lw=0.8, ls="--")
    ax1.set_xlabel("platen displacement / delta_y")
    ax1.set_ylabel("| |sigma_yy| / (2 sigma_y / sqrt 3) - 1 |")
    ax1.set_title("approach to the perfectly plastic limit")
    ax1.legend(fontsize=7)
    h = results["hardening"]
    f = np.array(curves["hardening"]["factor"])
    ax2.semilogy(f[1:], np.maximum(np.abs(h["slope_error_by_step"]), 1e-16), "o-", ms=4,
                 label="mpm, particles")
    ax2.set_xlabel("platen displacement / delta_y")
    ax2.set_ylabel("| slope / slope_ray - 1 |")
    ax2.set_title(f"hardening H = E/10: slope_ray = {h['slope_exact'] / 1e8:.4f} E")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
