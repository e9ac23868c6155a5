# %% [markdown]
# # Smooth rigid strip footing on weightless frictional soil (Prandtl-Reissner)
#
# A smooth rigid strip footing of width B is pushed into a weightless, perfectly plastic
# cohesive-frictional soil (cohesion c, friction angle phi, associated flow) in plane strain.
# The exact limit pressure (Prandtl 1920, Reissner 1924) is
#
#     q_u = c N_c,   N_c = (N_q - 1) cot(phi),   N_q = exp(pi tan(phi)) tan^2(45 deg + phi/2),
#
# N_c = 8.345 for phi = 10 deg and 14.835 for phi = 20 deg. The soil is Mohr-Coulomb
# (:class:`gimpx.MohrCoulomb`) or Drucker-Prager fitted to it in plane strain
# (:class:`gimpx.DruckerPrager`, ``match = "plane_strain"``), which has the same plane-strain
# limit load for associated flow.
#
# **Model.** The scene of :func:`gimpx.problems.strip_footing` (half of the problem, the
# footing a displacement condition on the vertical component of the top grid plane within
# 0 <= x <= B/2, rollers on the other sides, uGIMP with one point per cell) with the material
# swapped, the points kept as fixed quadrature points (small-strain theory: the limit load is a
# plateau, not a peak) and a larger block than for the Tresca soil: 6B wide and 4B deep. The
# Prandtl-Reissner mechanism of phi = 20 deg is about 3B long; with the block 2.5B deep the
# coarse-grid load is 10 % lower (measured -6.2 % against +4.2 % at 4B; 9B x 5B changes the 4B
# result by 2e-5). E / c = 1e4, nu = 0.3. q is the footing reaction over the half-width at the
# last step, on the plateau.

# %%
"""Prandtl-Reissner's strip footing on c-phi soil with Mohr-Coulomb and Drucker-Prager."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.materials import DruckerPrager, MohrCoulomb  # noqa: E402
from gimpx.problems import (  # noqa: E402
    Problem,
    gathered,
    is_root,
    prepare,
    provenance,
    run_footing,
    save_results,
    strip_footing,
    write_result,
)

E, NU, COHESION = 1.0e4, 0.3, 1.0
WIDTH, DEPTH = 6.0, 4.0  # the soil block, in units of B
#: settlement / B and load steps per friction angle (the plateau is reached at about half)
LOADING = {10.0: (0.008, 8), 20.0: (0.016, 8)}


def prandtl_reissner(phi_deg: float) -> float:
    """N_c = (N_q - 1) cot(phi), N_q = exp(pi tan(phi)) tan^2(45 + phi/2) (phi in degrees)."""
    t = np.tan(np.radians(phi_deg))
    n_q = np.exp(np.pi * t) * np.tan(np.radians(45.0 + 0.5 * phi_deg)) ** 2
    return float((n_q - 1.0) / t)


def frictional_footing(material: str, phi: float, cells_per_half_width: int) -> Problem:
    """The strip footing of :func:`gimpx.problems.strip_footing` on Mohr-Coulomb ("mc") or
    plane-strain-fitted Drucker-Prager ("dp") soil with friction angle ``phi`` (associated),
    fixed points, the block WIDTH x DEPTH."""
    settlement, steps = LOADING[phi]
    problem = strip_footing(cells_per_half_width, 1, width=WIDTH, depth=DEPTH, E=E, nu=NU,
                            c_u=COHESION, settlement=settlement, steps=steps)
    soil = MohrCoulomb(E, NU, COHESION, phi) if material == "mc" else \
        DruckerPrager(E, NU, COHESION, phi, match="plane_strain")
    scene = dataclasses.replace(problem.scene, material=soil, move_points=False,
                                name=f"footing_{material}_phi{phi:g}")
    return Problem(scene, problem.parameters)


def observed_orders(h: list[float], errors: list[float]) -> list[float]:
    """log(|e_k| / |e_k+1|) / log(h_k / h_k+1) for successive grids."""
    return [float(np.log(abs(errors[k]) / abs(errors[k + 1])) / np.log(h[k] / h[k + 1]))
            for k in range(len(h) - 1)]


# %% [markdown]
# ## Refinement and pictures

# %%
def main(out: str | Path = "results/footing_frictional", screenshot: bool = True,
         images: str | Path | None = None, grids=(2, 4, 8), angles=(10.0, 20.0),
         materials=("dp", "mc"), mc_grids=(2, 4)) -> dict:
    """Run every material, friction angle and grid (cells per footing half-width; Mohr-Coulomb
    on ``mc_grids``, its Newton being slow on the nonsmooth surface); write the curves, the
    plastic-strain picture of the finest Drucker-Prager run at the largest angle,
    ``results.json`` and ``result.json`` (the key numbers).

    Returns:
        Per run label ``{material}_phi{phi}_n{n}``: the curve, the plateau q / c, its error
        against c N_c, the time; per material and angle the errors and observed orders.
    """
    out = prepare(out)
    started = provenance()
    results: dict = {"N_c": {f"{phi:g}": prandtl_reissner(phi) for phi in angles}, "runs": {}}
    finest = None
    for material in materials:
        for phi in angles:
            n_c = prandtl_reissner(phi)
            for n in (mc_grids if material == "mc" else grids):
                problem = frictional_footing(material, phi, n)
                solver, rows = run_footing(problem)
                label = f"{material}_phi{phi:g}_n{n}"
                if material == "dp" and phi == max(angles) and n == max(grids):
                    finest = (solver, label)
                if not is_root():
                    continue
                q = rows["q"][-1]
                results["runs"][label] = {
                    "material": material, "phi": phi, "h_over_B": 0.5 / n,
                    "settlement": rows["settlement"], "q": rows["q"], "q_end": q,
                    "error": q / n_c - 1.0, "plateau_change_last_step":
                        rows["q"][-1] / rows["q"][-2] - 1.0,
                    "newton_iterations_total": int(sum(rows["iterations"])),
                    "failure": rows["failure"], "iterations": rows["iterations"],
                    "time": rows["time"], "points": rows["points"]}
                print(f"{label:18s} h = B/{2 * n:<3d} q = {q:.4f} c (N_c = {n_c:.4f}), error "
                      f"{100 * (q / n_c - 1):+.2f} %, {rows['time']:.1f} s"
                      + (f" (stopped: {rows['failure']})" if rows["failure"] else ""))
    pictured = gathered(finest[0]) if screenshot and finest is not None else None
    if not is_root():
        return {}
    summary: dict = {}
    for material in materials:
        for phi in angles:
            runs = [results["runs"][f"{material}_phi{phi:g}_n{n}"]
                    for n in (mc_grids if material == "mc" else grids)]
            h = [r["h_over_B"] for r in runs]
            e = [r["error"] for r in runs]
            summary[f"{material}_phi{phi:g}"] = {"h_over_B": h, "errors": e,
                                                 "observed_orders": observed_orders(h, e)}
    results["summary"] = summary
    _curves(results, out / "footing_frictional_curves.png")
    names = ["footing_frictional_curves.png"]
    if pictured is not None:
        from gimpx.plot import plot_points

        plotter = plot_points(pictured, field="eq_plastic_strain",
                              screenshot=out / "footing_frictional_plastic_strain.png",
                              title=f"eq_plastic_strain, {finest[1]}", cmap="magma",
                              window_size=(1000, 800))
        plotter.close()
        names.append("footing_frictional_plastic_strain.png")
    save_results(out, "footing_frictional", results)
    key = {"demo": "footing_frictional",
           "reference": "Prandtl-Reissner: q_u = c N_c, N_c = (N_q - 1) cot(phi)",
           "N_c": results["N_c"], "summary": summary,
           "runs": {k: {kk: v[kk] for kk in ("material", "phi", "h_over_B", "q_end", "error",
                                              "failure", "time", "points")}
                    for k, v in results["runs"].items()}}
    write_result(out, key, started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, Path(images))
    return results


def _curves(results: dict, path: Path) -> None:
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.3))
    styles = {"dp": "--", "mc": "-"}
    for r in results["runs"].values():
        n = round(0.5 / r["h_over_B"])
        ax0.plot(r["settlement"], np.array(r["q"]) / prandtl_reissner(r["phi"]),
                 styles[r["material"]], lw=0.6 + 0.3 * n ** 0.5,
                 label=f"{r['material']}, phi = {r['phi']:g}, h = B/{2 * n}")
    ax0.axhline(1.0, color="k", lw=0.8)
    ax0.set_xlabel("settlement / B")
    ax0.set_ylabel("q / (c N_c)")
    ax0.set_title("smooth strip footing on c-phi soil, E / c = 1e4")
    ax0.legend(fontsize=6, loc="lower right", ncol=2)
    for key, s in results["summary"].items():
        ax1.loglog(s["h_over_B"], 100 * np.abs(s["errors"]), "o" + styles[key[:2]], label=key)
    ax1.set_xlabel("h / B")
    ax1.set_ylabel("| q / (c N_c) - 1 |  (%)")
    ax1.set_title("limit pressure error")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# %% [markdown]
# ## Points per cell, B-bar and the MPM set-up (``--points-per-cell``)
#
# The Prandtl-Reissner runs above use one point per cell and the grid-plane footing. With
# associated flow the plastic strain dilates (its volumetric part is sin(psi) times the
# shear), a kinematic constraint like incompressibility; with 2 x 2 points per cell the
# grid's displacements must meet it at four points per cell. The study runs Drucker-Prager
# phi = 20 at h = B/8 and B/16 with fixed points and the grid-plane footing (1 point per cell;
# 2 x 2 points; 2 x 2 with B-bar over the stencil groups and over the cells), and in the MPM
# set-up: the footing as a penalty on the top row of particles under the half-footing
# (``gimpx.problems.penetrating_footing``, smooth), empty cells 0.75 B above the surface,
# moving points with B-bar (uGIMP 1 point per cell; cpGIMP 2 x 2 points, group and cell
# patch). q is the reaction over the half-width at each step of the same settlement of
# 0.016 B. ``python demos/footing_frictional.py --points-per-cell`` writes
# ``results/footing_frictional_ppc/result.json`` (stored as
# ``docs/results/footing_frictional_ppc.json``).

# %%
PPC_PHI = 20.0
#: (label, points per cell, scheme, B-bar patch or None, the MPM set-up)
PPC_CASES = (("fixed, 1 point per cell", 1, "ugimp", None, False),
             ("fixed, 2 x 2 points", 2, "ugimp", None, False),
             ("fixed, 2 x 2 points, B-bar over the groups", 2, "ugimp", "group", False),
             ("fixed, 2 x 2 points, B-bar over the cells", 2, "ugimp", "cell", False),
             ("MPM, 1 point per cell, B-bar", 1, "ugimp", "group", True),
             ("MPM, 2 x 2 points, B-bar over the groups", 2, "cpgimp", "group", True),
             ("MPM, 2 x 2 points, B-bar over the cells", 2, "cpgimp", "cell", True))


def ppc_case(n: int, ppc: int, scheme: str, patch: str | None, mpm: bool,
             dilatancy: str = "local", move: bool = True, face: str | None = None,
             phi: float = PPC_PHI) -> Problem:
    """One case of the points-per-cell study on ``n`` cells per half-width (module text);
    ``dilatancy`` is B-bar's (:class:`gimpx.BBar`), ``move`` = False keeps the points of the
    MPM set-up fixed, ``face`` is where its footing's penalty acts (None: the points'
    centres; "+y": their top faces); ``phi`` the friction (and dilation) angle."""
    from gimpx.kinematics import BBar
    from gimpx.problems import penetrating_footing

    settlement, steps = LOADING[phi]
    soil = DruckerPrager(E, NU, COHESION, phi, match="plane_strain")
    if mpm:
        problem = penetrating_footing(n, ppc, penetration=settlement, steps=steps, rough=False,
                                      width=WIDTH, depth=DEPTH, E=E, nu=NU, c_u=COHESION,
                                      scheme=scheme, line_search=4, patch=patch or "group",
                                      face=face)
        scene = problem.scene
        scene.material = soil
        scene.points.state = soil.initial_state(scene.points.count)
        scene.effects = [BBar(patch=e.patch, dilatancy=dilatancy) if isinstance(e, BBar)
                         else e for e in scene.effects]
        scene.move_points = move
        return problem
    problem = strip_footing(n, ppc, width=WIDTH, depth=DEPTH, E=E, nu=NU, c_u=COHESION,
                            settlement=settlement, steps=steps)
    effects = list(problem.scene.effects) + ([BBar(patch=patch, dilatancy=dilatancy)]
                                             if patch else [])
    scene = dataclasses.replace(problem.scene, material=soil, move_points=False,
                                scheme=scheme, effects=effects)
    scene.points.state = soil.initial_state(scene.points.count)
    return Problem(scene, problem.parameters)


def _run_case(problem: Problem, mpm: bool, key: str, n_c: float, phi: float,
              width: int) -> dict:
    """Run one case of a study (the MPM set-up or the fixed one), print its line and return
    q per step, q and its error at the end, the largest q, the failure and the time."""
    from gimpx.problems import run_penetrating_footing

    _, rows = (run_penetrating_footing if mpm else run_footing)(problem)
    q = [float(v) for v in rows["q"]]
    print(f"{key:{width}s} q = {q[-1]:.3f} c at {LOADING[phi][0]:g} B "
          f"({100 * (q[-1] / n_c - 1):+.1f} %), largest {max(q):.3f}"
          + (f" (stopped: {rows['failure']})" if rows["failure"] else ""), flush=True)
    return {"q": q, "q_end": q[-1], "error_end": q[-1] / n_c - 1.0, "q_max": max(q),
            "failure": rows["failure"], "time": rows["time"]}


def points_per_cell_study(out: str | Path = "results/footing_frictional_ppc",
                          grids=(4, 8)) -> dict:
    """Run :data:`PPC_CASES` on ``grids`` (cells per half-width); write result.json."""

    out = prepare(out)
    started = provenance()
    n_c = prandtl_reissner(PPC_PHI)
    runs: dict = {}
    for n in grids:
        for label, ppc, scheme, patch, mpm in PPC_CASES:
            key = f"{label}, h = B/{2 * n}"
            runs[key] = {"case": label, "h_over_B": 0.5 / n, "points_per_cell": ppc ** 2,
                         "scheme": scheme, "bbar_patch": patch, "mpm": mpm,
                         **_run_case(ppc_case(n, ppc, scheme, patch, mpm), mpm, key, n_c,
                                     PPC_PHI, 55)}
    result = {"demo": "footing_frictional", "study": "points_per_cell", "phi": PPC_PHI,
              "N_c": n_c, "settlement_over_B": LOADING[PPC_PHI][0], "runs": runs}
    write_result(out, result, started)
    return result


# %% [markdown]
# ## The dilatancy averaged over B-bar's patches
#
# ``BBar(dilatancy="patch")`` (:mod:`gimpx.materials.patch_dilatancy`) gives every point of a
# patch the patch's mean plastic volume change, which leaves one dilatancy constraint per
# patch, as one point per cell has. The study runs the 2 x 2 cases with it: fixed points with
# the patches of the stencil groups and of the cells of the points' centres (``"centre"``), and
# the MPM set-up over the centres' cells (cpGIMP, moving points, and once kept fixed) with the
# footing's penalty on the top faces of the top row of particles (``face = "+y"``, where the
# footing touches the soil) and on their centres (a quarter cell deeper), on
# h = B/8, B/16, B/32 (``python demos/footing_frictional.py --patch-dilatancy``, writing
# ``results/footing_frictional_patch/result.json``, stored as
# ``docs/results/footing_frictional_patch.json``).

# %%
#: (label, points per cell, scheme, B-bar patch, the MPM set-up, dilatancy, moving points,
#: where the MPM footing acts)
PATCH_CASES = (
    ("fixed, 2 x 2 points, dilatancy over the groups", 2, "ugimp", "group", False, "patch",
     False, None),
    ("fixed, 2 x 2 points, dilatancy over the centres' cells", 2, "ugimp", "centre", False,
     "patch", False, None),
    ("MPM, 2 x 2 points, dilatancy over the centres' cells, footing on the top faces", 2,
     "cpgimp", "centre", True, "patch", True, "+y"),
    ("MPM, 2 x 2 points, dilatancy over the centres' cells, footing on the centres", 2,
     "cpgimp", "centre", True, "patch", True, None),
    ("MPM set-up, points kept fixed, 2 x 2, dilatancy over the centres' cells, footing on "
     "the top faces", 2, "cpgimp", "centre", True, "patch", False, "+y"),
    ("MPM, 2 x 2 points, B-bar over the centres' cells, local dilatancy, footing on the top "
     "faces", 2, "cpgimp", "centre", True, "local", True, "+y"),
    ("MPM, 1 point per cell, B-bar, footing on the top faces", 1, "ugimp", "group", True,
     "local", True, "+y"))


#: the cases run for another friction angle (``--phi``): fixed points over the groups and the
#: centres' cells, the MPM set-up with the footing on the top faces
PATCH_CASES_OTHER_ANGLE = PATCH_CASES[:3]


def patch_dilatancy_study(out: str | Path = "results/footing_frictional_patch",
                          grids=(4, 8, 16), phi: float = PPC_PHI) -> dict:
    """Run :data:`PATCH_CASES` (:data:`PATCH_CASES_OTHER_ANGLE` for a ``phi`` other than
    :data:`PPC_PHI`) on ``grids`` (cells per half-width); write result.json."""

    out = prepare(out)
    started = provenance()
    n_c = prandtl_reissner(phi)
    cases = PATCH_CASES if phi == PPC_PHI else PATCH_CASES_OTHER_ANGLE
    runs: dict = {}
    for n in grids:
        for label, ppc, scheme, patch, mpm, dilatancy, move, face in cases:
            key = f"{label}, h = B/{2 * n}"
            run = _run_case(ppc_case(n, ppc, scheme, patch, mpm, dilatancy, move, face, phi),
                            mpm, key, n_c, phi, 75)
            runs[key] = {"case": label, "h_over_B": 0.5 / n, "points_per_cell": ppc ** 2,
                         "scheme": scheme, "bbar_patch": patch, "dilatancy": dilatancy,
                         "mpm": mpm, "moving_points": move, "footing_face": face, **run,
                         "error_max": run["q_max"] / n_c - 1.0}
    result = {"demo": "footing_frictional", "study": "patch_dilatancy", "phi": phi,
              "N_c": n_c, "settlement_over_B": LOADING[phi][0], "runs": runs}
    write_result(out, result, started)
    return result


# %% [markdown]
# ## Why the moving-point load rises past a quarter of a cell
#
# The footing of the MPM set-up is a penalty on a set of particles (those under the
# half-footing at the start). Under a smooth footing the soil, and with it these particles,
# slides outward; once the edge particle has passed the footing's edge the penalty pushes the
# soil beyond it, on a wider base. ``python demos/footing_frictional.py --footing-slide``
# (``results/footing_frictional_slide/result.json``, stored as
# ``docs/results/footing_frictional_slide.json``) runs the 2 x 2 MPM case with the averaged
# dilatancy on h = B/16 to 0.032 B in 16 steps, smooth and rough (u_x = 0 as well), and records
# at each step q and the position of the footing particles' outermost centre and face.

# %%
def footing_slide_study(out: str | Path = "results/footing_frictional_slide",
                        n: int = 8, penetration: float = 0.032) -> dict:
    """The smooth and the rough footing of the MPM set-up on ``n`` cells per half-width to
    ``penetration`` B in 16 steps (module text)."""
    from gimpx.errors import GimpxError
    from gimpx.problems import FOOTING, penetrating_footing
    from gimpx.solver import Solver

    out = prepare(out)
    started = provenance()
    n_c = prandtl_reissner(PPC_PHI)
    runs: dict = {}
    for rough in (False, True):
        soil = DruckerPrager(E, NU, COHESION, PPC_PHI, match="plane_strain")
        problem = penetrating_footing(n, 2, penetration=penetration, steps=16, rough=rough,
                                      width=WIDTH, depth=DEPTH, E=E, nu=NU, c_u=COHESION,
                                      scheme="cpgimp", line_search=4, patch="centre",
                                      face="+y")
        from gimpx.kinematics import BBar

        scene = problem.scene
        scene.material = soil
        scene.points.state = soil.initial_state(scene.points.count)
        scene.effects = [BBar(patch="centre", dilatancy="patch") if isinstance(e, BBar) else e
                         for e in scene.effects]
        scene.validate()
        solver = Solver(scene)
        h, half = problem.parameters["h"], 0.5 * problem.parameters["B"]
        x0 = solver.points.x
        footing = np.asarray(solver.points.ids)[(x0[:, 0] <= half)
                                                 & (x0[:, 1] >= -0.25 * h)]
        rows: dict = {"settlement_over_B": [], "q": [], "error": [],
                      "edge_centre_x_over_half_width": [], "edge_face_x_over_half_width": [],
                      "failure": None}
        for k, lam in enumerate(scene.loading.factors(), start=1):
            try:
                record = solver.advance(float(lam), k)
            except GimpxError as exc:  # (a ConvergenceError too) the run stops there
                rows["failure"] = str(exc)
                break
            points = solver.points
            on = np.isin(points.ids, footing)
            q = -record.reactions[FOOTING][1] / (problem.parameters["c_u"] * half)
            rows["settlement_over_B"].append(penetration * float(lam))
            rows["q"].append(float(q))
            rows["error"].append(float(q / n_c - 1.0))
            rows["edge_centre_x_over_half_width"].append(float(points.x[on, 0].max() / half))
            rows["edge_face_x_over_half_width"].append(
                float((points.x[on, 0] + points.half_width[on, 0]).max() / half))
        runs["rough" if rough else "smooth"] = rows
        print(f"{'rough' if rough else 'smooth'}: q / c N_c - 1 = "
              + ", ".join(f"{100 * e:+.1f}" for e in rows["error"]) + " %", flush=True)
    result = {"demo": "footing_frictional", "study": "footing_slide", "phi": PPC_PHI,
              "N_c": n_c, "h_over_B": 0.5 / n, "runs": runs}
    write_result(out, result, started)
    return result


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points-per-cell", action="store_true",
                        help="the study of points per cell, B-bar and the MPM set-up instead")
    parser.add_argument("--patch-dilatancy", action="store_true",
                        help="the study of the dilatancy averaged over B-bar's patches")
    parser.add_argument("--phi", type=float, default=PPC_PHI, choices=sorted(LOADING),
                        help="with --patch-dilatancy: the friction angle (default 20; 10 runs "
                             "the fixed cases and the MPM one with the footing on the faces)")
    parser.add_argument("--footing-slide", action="store_true",
                        help="the smooth and the rough footing of particles to 0.032 B")
    args = parser.parse_args()
    if args.footing_slide:
        footing_slide_study()
    elif args.patch_dilatancy:
        if args.phi == PPC_PHI:
            patch_dilatancy_study()
        else:
            patch_dilatancy_study(f"results/footing_frictional_patch_phi{args.phi:g}",
                                  phi=args.phi)
    elif args.points_per_cell:
        points_per_cell_study()
    else:
        main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
