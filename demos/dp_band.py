# %% [markdown]
# # A regularised Drucker-Prager shear band in plane-strain compression
#
# A Drucker-Prager block W x H = 1 x 2 (E = 1000, nu = 0.3; the plane-strain fit of the cone
# to Mohr-Coulomb with friction angle phi = 30 degrees and dilation angle psi = 10 degrees,
# ``--psi`` for another; cohesion c0 = 0.3 softening linearly with the equivalent plastic
# strain a, H = dc/da = -20, down to a residual cohesion of 0.09) is compressed between smooth
# platens without confinement: rollers on x = 0 (a symmetry plane) and on y = 0 (a smooth
# base), and a prescribed vertical displacement of the top y = 2 with the horizontal one free
# (:func:`gimpx.problems.shear_band_block` with ``material=``). The corner square x, y < 0.1
# has a 10 % lower cohesion (the imperfection). Small strain, fixed points, 3 x 3 points per
# cell, uGIMP.
#
# **Gradient model**: ``GradientPlasticity.from_band_width(0.3, H)``, the c for which the 1D
# plastic zone of linear softening of the regularised cohesion c(a) + H_chi (a - a_bar) is
# 0.3 wide, with the default coupling modulus H_chi = 10 |H| (docs/gradient_plasticity.md,
# "Frictional materials"). Across a developed band the stress is nearly uniform, so the 1D
# profile a = A (1 + cos(k d) / |cos theta|) applies along the normal d; its full width at
# half maximum is ``FWHM_1D`` = 2 arccos((1 - |cos theta|) / 2) / k.
#
# **What is measured** (:func:`gimpx.problems.band_by_area`, in the reference configuration):
# the points whose a exceeds half its largest value; their principal axis gives the band's
# angle from the x axis (the direction of the minor compressive principal stress), their area
# over their length the width normal to the band (the full width at half maximum of a straight
# band). The same for the last step's increment of a (the active band). The angle is compared
# with Roscoe's 45 + psi/2, Arthur's 45 + (phi + psi)/4 and Coulomb's 45 + phi/2 (Vardoulakis
# & Sulem, Bifurcation Analysis in Geomechanics, 1995, ch. 2; the bifurcation angle of a
# non-associated Drucker-Prager material lies between Roscoe's and Coulomb's). Each step's
# Kuhn-Tucker report of the gradient term is kept.
#
# **The developed band against bifurcation theory.** The band of the accumulated a keeps the
# inclination it had as it formed at the peak, while the out-of-plane stress still had its
# elastic value; the developed band (the last step's increment) turns as the block softens in
# plastic plane strain. Its reference is the first band of the material's own continuum
# tangent in plastic plane strain (:func:`gimpx.analytical.drucker_prager_band`, the acoustic
# tensor of Rudnicki & Rice 1975: 53.96 degrees here, with h_crit = 4.9 above the model's
# plastic modulus xi^2 H = -13.8). ``--bbar`` runs with B-bar over the stencil groups,
# ``--aspect`` with rectangular cells (h_y / h_x), whose diagonals are not at 45 degrees.
#
# Run: ``python demos/dp_band.py`` (grids 10, 20 and 30 cells across the width, a few
# minutes on one core; writes ``results/dp_band/result.json``, stored as
# ``docs/results/dp_band.json``, and ``docs/images/dp_band.png``). The variants stored:
# ``--bbar --out results/dp_band_bbar`` (``docs/results/dp_band_bbar.json``) and
# ``--grids 20 --aspect A --out results/dp_band_aspect_A`` for A = 1.5 and 0.75
# (``docs/results/dp_band_aspect_1.5.json``, ``..._0.75.json``).
#
# **In the MPM proper** (``--mpm``): the same block with moving points, Hencky finite strain,
# two columns of empty cells beyond the free side x = 1 into which the material spreads, and
# the top platen on the top row of particles (:class:`gimpx.ParticleDisplacement`, so that it
# follows them), with the line search; ``--end U`` continues the loading in steps of 1e-3 to
# a top displacement U, far past the peak. Stored: ``--mpm --out results/dp_band_mpm``
# (``docs/results/dp_band_mpm.json``, ``docs/images/dp_band_mpm.png``) and ``--mpm --end 0.05
# --out results/dp_band_mpm_to_0.05`` (``docs/results/dp_band_mpm_to_0.05.json``,
# ``docs/images/dp_band_mpm_to_0.05.png``).

# %%
"""Gradient-regularised Drucker-Prager shear band in plane-strain compression: band angle
against Roscoe / Arthur / Coulomb, band width under refinement, Kuhn-Tucker."""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gimpx  # noqa: E402
from gimpx.analytical import drucker_prager_band  # noqa: E402
from gimpx.gradient import MODULUS_FACTOR, GradientPlasticity  # noqa: E402
from gimpx.problems import (  # noqa: E402
    SHEAR_BAND_TOP,
    band_by_area,
    prepare,
    provenance,
    shear_band_block,
    write_result,
)
from gimpx.solver import Solver  # noqa: E402

GRIDS = (10, 20, 30)  # cells across the width (the height has twice as many)
E, NU = 1000.0, 0.3
PHI, PSI = 30.0, 10.0  # friction and dilation angles (degrees)
COHESION, HARDENING, RESIDUAL = 0.3, -20.0, 0.09
BAND_WIDTH = 0.3  # the 1D zone width 2a of the gradient model
IMPERFECTION = 0.1
#: the top displacement at which the bands of all grids are compared: past the peak, the
#: band's core just softened to the residual cohesion (a_r = (c0 - c_r) / |H| = 0.0105)
COMPARE_AT = 4.0e-3
#: top displacements: one elastic step, steps of 2e-4 over the peak, then of 5e-4
DISPLACEMENTS = tuple(float(u) for u in np.round(np.concatenate(
    [[1.0e-3], 1.0e-3 + 2e-4 * np.arange(1, 6), 2.0e-3 + 5e-4 * np.arange(1, 17)]), 10))
#: ``--mpm``: columns of empty cells beyond the free side x = 1
MPM_EMPTY_CELLS = 2
KUHN_TUCKER = ("max_yield_elastic", "min_increment", "max_consistency", "balance",
               "plastic_points", "floored_points")


def material(psi: float = PSI) -> gimpx.DruckerPrager:
    """The softening Drucker-Prager material of the demo (module docstring)."""
    return gimpx.DruckerPrager(E, NU, COHESION, PHI, psi, match="plane_strain",
                               hardening=HARDENING, residual_cohesion=RESIDUAL)


def fwhm_1d(width: float = BAND_WIDTH, hardening: float = HARDENING) -> float:
    """The full width at half maximum of the 1D zone's profile 1 + cos(k d) / |cos theta|
    (:meth:`GradientPlasticity.zone`)."""
    term = GradientPlasticity.from_band_width(width, hardening)
    k, theta = GradientPlasticity.zone(term.c, hardening, MODULUS_FACTOR * -hardening)
    return float(2.0 * np.arccos((1.0 - abs(np.cos(theta))) / 2.0) / k)


def three_grid_fit(h, q) -> dict | None:
    """q(h) = q_0 + C h^p through three grids (exact: three parameters): p from
    (q_1 - q_2) / (q_2 - q_3) = (h_1^p - h_2^p) / (h_2^p - h_3^p) by bisection on
    [0.05, 8], or None when the differences change sign (no monotone trend) or no p fits."""
    h, q = np.asarray(h, dtype=float), np.asarray(q, dtype=float)
    if h.size != 3 or not np.all(np.isfinite(q)):
        return None
    d1, d2 = q[0] - q[1], q[1] - q[2]
    if d1 * d2 <= 0.0:
        return None
    target = d1 / d2

    def gap(p):
        return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - target

    lo, hi = 0.05, 8.0
    if gap(lo) * gap(hi) > 0.0:
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(lo) * gap(mid) > 0.0 else (lo, mid)
    p = 0.5 * (lo + hi)
    C = d2 / (h[1] ** p - h[2] ** p)
    return {"p": float(p), "q0": float(q[2] - C * h[2] ** p), "C": float(C)}


def from_horizontal(angle: float) -> float:
    """The band's inclination to the x axis in [0, 90] from band_by_area's [0, 180)."""
    return float(min(angle, 180.0 - angle)) if np.isfinite(angle) else float("nan")


# %% [markdown]
# ## One grid

# %%
def displacements(end: float | None = None) -> tuple[float, ...]:
    """The top displacements: ``DISPLACEMENTS``, continued beyond their last 1e-2 in steps
    of 1e-3 up to ``end``."""
    if end is None or end <= DISPLACEMENTS[-1]:
        return DISPLACEMENTS
    more = DISPLACEMENTS[-1] + 1e-3 * np.arange(1, int(round((end - DISPLACEMENTS[-1]) / 1e-3))
                                                + 1)
    return DISPLACEMENTS + tuple(float(u) for u in np.round(more, 10))


def run(cells: int, psi: float, bbar: bool = False, aspect: float = 1.0, mpm: bool = False,
        end: float | None = None) -> dict:
    """Run one grid to the last displacement (a failed step ends the run, what converged is
    kept) and measure the band; ``bbar``: with B-bar over the stencil groups; ``aspect``:
    the cells' h_y / h_x (the rows are round(2 cells / aspect)); ``mpm``: moving points,
    Hencky finite strain, ``MPM_EMPTY_CELLS`` columns of empty cells beyond the free side and
    the top platen on the top row of particles (it follows them), with the line search;
    ``end``: the last top displacement (:func:`displacements`)."""
    rows = int(round(2 * cells / aspect))
    schedule = displacements(end)
    problem = shear_band_block(cells, gradient=True, width=BAND_WIDTH,
                               displacements=schedule, imperfection=IMPERFECTION,
                               material=material(psi), rows=rows,
                               empty_cells=MPM_EMPTY_CELLS if mpm else 0, move_points=mpm,
                               finite_strain=mpm, following_platen=mpm)
    if bbar:
        problem.scene.effects.append(gimpx.BBar())
    if mpm:
        problem.scene.solver.line_search = 8
    scene = problem.scene.validate()
    solver = Solver(scene)
    total = float(max(schedule))
    series: dict[str, list] = {k: [] for k in ("u", "force", "iterations", "a_max",
                                               "inclination", "width", "active_inclination",
                                               "active_width")}
    reports: dict[str, list] = {k: [] for k in KUHN_TUCKER}
    failure = None
    t0 = time.perf_counter()
    previous = solver.points.state["eq_plastic_strain"].copy()
    for k, lam in enumerate(scene.loading.factors(), start=1):
        previous = solver.points.state["eq_plastic_strain"].copy()
        try:
            record = solver.advance(float(lam), k)
        except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
            failure = {"step": k, "u": float(lam * total), "reason": str(exc)}
            break
        a = solver.points.state["eq_plastic_strain"]
        band = band_by_area(solver.points.x0, solver.points.volume0, a)
        active = band_by_area(solver.points.x0, solver.points.volume0, a - previous)
        series["u"].append(float(lam * total))
        series["force"].append(float(-record.reactions[SHEAR_BAND_TOP][1]))
        series["iterations"].append(int(record.iterations))
        series["a_max"].append(float(a.max()))
        series["inclination"].append(from_horizontal(band["angle"]))
        series["width"].append(float(band["width"]))
        series["active_inclination"].append(from_horizontal(active["angle"]))
        series["active_width"].append(float(active["width"]))
        report = record.terms["gradient_plasticity"]
        for key in KUHN_TUCKER:  # -inf (no point stayed elastic) is stored as None
            value = float(report[key])
            reports[key].append(value if np.isfinite(value) else None)
    points = solver.points
    a = points.state["eq_plastic_strain"].copy()
    increment = a - previous if failure is None else np.zeros_like(a)
    band = band_by_area(points.x0, points.volume0, a)
    active = band_by_area(points.x0, points.volume0, increment)
    worst = {"max_yield_elastic": max((v for v in reports["max_yield_elastic"]
                                       if v is not None), default=None),
             "min_increment": min(reports["min_increment"], default=None),
             "max_consistency": max(reports["max_consistency"], default=None),
             "max_balance": max(reports["balance"], default=None),
             "max_floored_points": max(reports["floored_points"], default=None)}
    peak = int(np.argmax(series["force"])) if series["force"] else None
    at = [i for i, u in enumerate(series["u"]) if abs(u - COMPARE_AT) < 1e-9]
    compare = None if not at else {key: series[key][at[0]] for key in series}
    out = {"cells": [cells, rows], "points": int(points.count),
           "cell_diagonal_deg": float(np.degrees(np.arctan2(2.0 / rows, 1.0 / cells))),
           "time_s": time.perf_counter() - t0, "failure": failure, **series,
           "band": {**band, "inclination": from_horizontal(band["angle"])},
           "active_band": {**active, "inclination": from_horizontal(active["angle"])},
           "at_compare": compare, "kuhn_tucker": worst, "kuhn_tucker_per_step": reports,
           "a_max": float(a.max()), "a_min": float(a.min()),
           "peak_force": None if peak is None else series["force"][peak],
           "peak_force_at_u": None if peak is None else series["u"][peak],
           "end_force": series["force"][-1] if series["force"] else None,
           "newton_iterations": int(sum(series["iterations"])),
           "max_newton_iterations": max(series["iterations"], default=None)}
    failed = "" if failure is None else f", fails at step {failure['step']}"
    c = {} if compare is None else compare
    print(f"{cells:3d} x {rows:3d}: {len(series['u'])} steps{failed} in "
          f"{out['time_s']:.0f} s; at u = {COMPARE_AT:g}: band at "
          f"{c.get('inclination', np.nan):.1f} deg, width {c.get('width', np.nan):.3f}, "
          f"active {c.get('active_width', np.nan):.3f}; end: band at "
          f"{out['band']['inclination']:.1f} deg, width {band['width']:.3f}, active at "
          f"{out['active_band']['inclination']:.1f} deg, width {active['width']:.3f}; a in "
          f"[{out['a_min']:.2e}, {out['a_max']:.2e}]; Kuhn-Tucker {worst}", flush=True)
    return {**out, "_x0": points.x0.copy(), "_x": points.x.copy(), "_a": a, "_da": increment}


# %% [markdown]
# ## All grids, the result file and the picture

# %%
def localisation(psi: float = PSI) -> dict:
    """The first band of the material's own continuum tangent in plastic plane strain
    (:func:`gimpx.analytical.drucker_prager_band`): its inclination and critical plastic
    modulus, against the model's plastic modulus xi^2 H (a band can form where h_crit
    exceeds it)."""
    one = material(psi)
    eta, xi, eta_bar = one.constants
    angle, h_crit = drucker_prager_band(NU, eta, eta_bar, one.shear_modulus)
    return {"angle_deg": angle, "h_crit": h_crit, "h_model": xi * xi * HARDENING}


def main(out: str | Path = "results/dp_band", grids=GRIDS, psi: float = PSI,
         images: str | Path | None = None, bbar: bool = False, aspect: float = 1.0,
         mpm: bool = False, end: float | None = None, picture: str = "dp_band.png") -> dict:
    """Run ``grids`` (options as :func:`run`); write result.json (with its provenance) and
    the picture ``picture``."""
    out = prepare(out)
    started = provenance()
    term = GradientPlasticity.from_band_width(BAND_WIDTH, HARDENING)
    runs = {cells: run(cells, psi, bbar, aspect, mpm, end) for cells in grids}
    eta, xi, eta_bar = material(psi).constants
    result = {
        "demo": "dp_band",
        "material": {"E": E, "nu": NU, "phi": PHI, "psi": psi, "match": "plane_strain",
                     "cohesion": COHESION, "hardening": HARDENING,
                     "residual_cohesion": RESIDUAL, "eta": eta, "xi": xi, "eta_bar": eta_bar},
        "bbar": bool(bbar), "aspect": float(aspect), "mpm": bool(mpm),
        "empty_cells": MPM_EMPTY_CELLS if mpm else 0, "band_width": BAND_WIDTH, "c": term.c,
        "modulus": MODULUS_FACTOR * -HARDENING,
        "fwhm_1d": fwhm_1d(), "imperfection": IMPERFECTION,
        "displacements": list(displacements(end)),
        "angles_reference_deg": {"roscoe": 45.0 + psi / 2.0,
                                 "arthur": 45.0 + (PHI + psi) / 4.0,
                                 "coulomb": 45.0 + PHI / 2.0},
        "localisation": localisation(psi),
        "grids": {f"{r['cells'][0]}x{r['cells'][1]}": {k: v for k, v in r.items()
                                                       if not k.startswith("_")}
                  for r in runs.values()},
    }
    result["compare_at"] = COMPARE_AT
    result["residual_onset_a"] = (COHESION - RESIDUAL) / -HARDENING
    result["width_at_compare_by_grid"] = [
        None if runs[n]["at_compare"] is None else runs[n]["at_compare"]["width"]
        for n in grids]
    result["active_width_at_compare_by_grid"] = [
        None if runs[n]["at_compare"] is None else runs[n]["at_compare"]["active_width"]
        for n in grids]
    result["inclination_at_compare_by_grid"] = [
        None if runs[n]["at_compare"] is None else runs[n]["at_compare"]["inclination"]
        for n in grids]
    result["width_by_grid"] = [runs[n]["band"]["width"] for n in grids]
    h = [1.0 / n for n in grids]
    result["width_fit"] = {
        "form": "q(h) = q0 + C h^p through the three grids (no degree of freedom left)",
        "at_compare": three_grid_fit(h, [np.nan if v is None else v
                                         for v in result["width_at_compare_by_grid"]]),
        "end": three_grid_fit(h, result["width_by_grid"])}
    result["active_width_by_grid"] = [runs[n]["active_band"]["width"] for n in grids]
    result["inclination_by_grid"] = [runs[n]["band"]["inclination"] for n in grids]
    result["active_inclination_by_grid"] = [runs[n]["active_band"]["inclination"]
                                            for n in grids]
    result["active_inclination_at_compare_by_grid"] = [
        None if runs[n]["at_compare"] is None else runs[n]["at_compare"]["active_inclination"]
        for n in grids]
    _figure(runs, result, out / picture, grids)
    write_result(out, result, started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / picture, Path(images))
    return result


def _figure(runs: dict, result: dict, path: Path, grids) -> None:
    n = len(grids)
    fig, axes = plt.subplots(1, n + 2, figsize=(3.0 * n + 8.0, 5.2),
                             gridspec_kw={"width_ratios": [1.0] * n + [2.0, 2.0]})
    reference = result["angles_reference_deg"]
    for ax, cells in zip(axes[:n], grids, strict=True):
        r = runs[cells]
        x0, a = r["_x0"], r["_a"]
        sc = ax.scatter(x0[:, 0], x0[:, 1], c=a, s=2.0, cmap="magma")
        # the reference angles through the centre of the band (the points above half the
        # largest a), rising or falling as the band does
        inside = a >= 0.5 * a.max()
        centre = x0[inside].mean(axis=0)
        rising = r["band"]["angle"] < 90.0
        for name, style in (("roscoe", "c--"), ("coulomb", "g:")):
            t = np.radians(reference[name])
            slope = np.tan(t) if rising else -np.tan(t)
            xs = np.array([0.0, 1.0])
            ax.plot(xs, centre[1] + slope * (xs - centre[0]), style, lw=0.9, label=name)
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 2.0)
        ax.set_aspect("equal")
        # the last increment's band (the active one) and the bifurcation angle through it
        da = r["_da"]
        if da.max() > 0.0:
            live = da >= 0.5 * da.max()
            ax.scatter(x0[live, 0], x0[live, 1], s=0.25, c="c", alpha=0.3, lw=0,
                       label="developed band")
            middle = x0[live].mean(axis=0)
            t = np.radians(result["localisation"]["angle_deg"])
            slope = np.tan(t) if r["active_band"]["angle"] < 90.0 else -np.tan(t)
            xs = np.array([0.0, 1.0])
            ax.plot(xs, middle[1] + slope * (xs - middle[0]), "w-", lw=0.9,
                    label="bifurcation")
        ax.set_title(f"{r['cells'][0]} x {r['cells'][1]}: {r['band']['inclination']:.1f} deg, "
                     f"active {r['active_band']['inclination']:.1f}", fontsize=9)
        fig.colorbar(sc, ax=ax, shrink=0.6)
    axes[0].legend(fontsize=7, loc="lower right")
    colors = plt.cm.viridis(np.linspace(0.0, 0.8, n))
    for cells, color in zip(grids, colors, strict=True):
        r = runs[cells]
        axes[n].plot(np.array(r["u"]) * 1e3, r["force"], "o-", ms=3, color=color,
                     label=f"{r['cells'][0]} x {r['cells'][1]}")
    axes[n].axvline(COMPARE_AT * 1e3, color="gray", lw=0.6, ls=":")
    axes[n].set_xlabel("top displacement (1e-3)")
    axes[n].set_ylabel("platen force / W")
    axes[n].set_title("load-displacement")
    axes[n].legend(fontsize=7)
    h = 1.0 / np.array(grids)
    def values(key):
        return [np.nan if v is None else v for v in result[key]]

    axes[n + 1].plot(h, values("width_at_compare_by_grid"), "o-",
                     label=f"band of a at u = {COMPARE_AT:g}")
    axes[n + 1].plot(h, values("active_width_at_compare_by_grid"), "s-",
                     label=f"its increment at u = {COMPARE_AT:g}")
    axes[n + 1].plot(h, result["width_by_grid"], "o--", label="band of a, end")
    axes[n + 1].plot(h, result["active_width_by_grid"], "s--", label="last increment, end")
    axes[n + 1].axhline(result["fwhm_1d"], color="k", lw=0.8, label="1D zone (FWHM)")
    axes[n + 1].set_xlabel("cell size h")
    axes[n + 1].set_ylabel("band width normal to the band (FWHM)")
    axes[n + 1].set_ylim(bottom=0.0)
    axes[n + 1].set_title("band width under refinement")
    axes[n + 1].legend(fontsize=7)
    fig.suptitle(f"Drucker-Prager, phi = {PHI:g}, psi = {result['material']['psi']:g}: "
                 "equivalent plastic strain at the last step (reference configuration)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grids", type=int, nargs="+", default=list(GRIDS),
                        help=f"cells across the width (default {' '.join(map(str, GRIDS))})")
    parser.add_argument("--psi", type=float, default=PSI,
                        help=f"the dilation angle in degrees (default {PSI:g})")
    parser.add_argument("--bbar", action="store_true",
                        help="average the volumetric strain over the stencil groups (B-bar)")
    parser.add_argument("--aspect", type=float, default=1.0,
                        help="the cells' h_y / h_x (default 1: square cells)")
    parser.add_argument("--mpm", action="store_true",
                        help="moving points, finite strain, empty cells beyond the free side, "
                        "the platen on the particles")
    parser.add_argument("--end", type=float,
                        help="the last top displacement (default 1e-2; beyond it steps of "
                        "1e-3)")
    parser.add_argument("--out", default="results/dp_band")
    args = parser.parse_args()
    default = (tuple(args.grids) == GRIDS and args.psi == PSI and not args.bbar
               and args.aspect == 1.0)
    picture = ("dp_band" + ("_mpm" if args.mpm else "")
               + (f"_to_{args.end:g}" if args.end is not None else "") + ".png")
    main(out=args.out, grids=tuple(args.grids), psi=args.psi, bbar=args.bbar,
         aspect=args.aspect, mpm=args.mpm, end=args.end, picture=picture,
         images=Path(__file__).resolve().parents[1] / "docs" / "images" if default else None)
