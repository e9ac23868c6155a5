# %% [markdown]
# # A vertical cut beyond collapse: the flow into large deformation
#
# The vertical cut of `demos/slope_collapse.py` (height H, undrained clay: von Mises, perfect
# plasticity, c_u = sigma_y / sqrt 3, plane strain, uGIMP with one point per cell, h = H/10,
# rough base, roller at the back; `gimpx.problems.vertical_cut`) on a grid with 5 empty cells
# in front of the face and above the top, so that the material can flow into them. Finite
# strain (`gimpx.FiniteStrain()`, Hencky), moving points, E / c_u = 1e3.
#
# Under load control the run stops at the collapse load (gamma H / c_u about 3.88 at this
# h). Beyond it the load factor (it multiplies gravity: gamma H / c_u = 5 lambda) is an
# unknown: **indirect control** (`gimpx.IndirectControl`) prescribes in each step the
# increment of the mean settlement of the top points within 0.5 H of the face. The measure
# follows those points as particles: its vector c = sum_k s_k S_v(x_k) is formed again every
# step at their current positions.
#
# **What made the flow stop, and what carries it on.** With the default settings the run
# passes the plateau to a settlement of about 0.015 H and then points invert in a Newton
# iterate. A profile of the failing iterates (the smallest singular vectors of the reduced
# tangent, and the nodes with the largest corrections) shows the cause: the nodes of the
# first empty column in front of the toe, tied to the material only by slivers of the
# bulging points' domains (supports of 0.011-0.025 h^2, just above the extension's threshold
# of 0.01 h^2), form modes of the plastic tangent as soft as the collapse mechanism itself;
# the controlled measure does not see them, and every step starts with an out-of-balance
# force of the order of the nodal weights (the points have moved, their weights are formed
# anew), so the first corrections throw these nodes by O(H), independently of the step
# size. Two changes carry the flow on:
#
# - the extension of small-support nodes with a threshold of 0.2 h^2
#   (`gimpx.SmallSupportExtension(threshold=0.2)`), which ties those nodes to the body;
# - a backtracking line search on the Newton correction (`[solver] line_search = 8`): when
#   the iterate a correction leads to inverts points (or, after the first correction of a
#   step, raises the residual) the correction is halved, up to 8 times, instead of failing.
#
# **The load does not stay on the collapse plateau, and should not.** A perfectly plastic
# body has no equilibrium above the collapse load of its *current* shape; as the cut slumps
# (the crest settles, the toe bulges) that collapse load rises. The demo measures it
# directly: at stages of the flow the deformed points (positions, domains, volumes, masses)
# are frozen and loaded again from a stress-free state, small strain with fixed points,
# under the same indirect control; the plateau of that run is the collapse load of the
# deformed shape (independent of the stresses and of E). A geometrically linear run (small
# strain, fixed points) stays on the plateau of the initial shape over the whole settlement.

# %%
"""A vertical cut beyond collapse: indirect control into large deformation (finite strain)."""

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
from gimpx.problems import failure_reason, provenance, save_results, write_result  # noqa: E402

N_MAX = problems.CUT_N_MAX  # gamma H / c_u at load factor 1
UPPER_BOUND = 3.83  # Chen (1975), toe circle
EXACT_ABOUT = 3.78  # finite-element limit analysis, about (Pastor et al. 2000)
THRESHOLD = 0.2  # of the small-support extension in the flow run
LINE_SEARCH = 8


def controlled_points(points, cut: dict) -> np.ndarray:
    """The ids of the top row of points within 0.5 H of the face (reference positions)."""
    x0 = points.x0
    top = (x0[:, 1] > cut["height"] - cut["h"]) & (x0[:, 0] > cut["face"] - 0.5 * cut["height"])
    return points.ids[np.flatnonzero(top)]


def control(ids: np.ndarray, total: float) -> gimpx.IndirectControl:
    """The mean settlement of the points ``ids`` (component 1, sign -1 / n)."""
    return gimpx.IndirectControl(ids=ids.tolist(), signs=[-1.0 / ids.size] * ids.size,
                                 component=1, total=total)


def flow_problem(cells: int = 10, empty: int = 5, E: float = 1e3, finite: bool = True,
                 threshold: float = THRESHOLD, steps: int = 40, d_settle: float = 0.01,
                 line_search: int = LINE_SEARCH) -> tuple[problems.Problem, np.ndarray]:
    """The cut with ``empty`` cells in front and above, the extension with ``threshold``,
    finite strain (or small strain with fixed points), indirect control of the mean
    settlement in ``steps`` steps of ``d_settle`` H. Returns the problem and the ids of the
    controlled points."""
    effects = [gimpx.SmallSupportExtension(threshold)]
    if finite:
        effects.insert(0, gimpx.FiniteStrain())
    problem = problems.vertical_cut(cells, 1, empty, effects, E=E)
    scene = problem.scene
    scene.move_points = finite
    ids = controlled_points(scene.points, problem.parameters)
    scene.loading = gimpx.Loading(steps=steps, control=control(ids, steps * d_settle))
    scene.solver.line_search = line_search
    return problem, ids


def crest_id(points, cut: dict) -> int:
    """The id of the crest point: the top point next to the face."""
    return int(points.ids[int(np.argmin(np.linalg.norm(
        points.x0 - [cut["face"], cut["height"]], axis=1)))])


def follow(problem: problems.Problem, ids: np.ndarray, stop_at: float | None = None,
           stages=()) -> dict:
    """Run the steps; per step gamma H / c_u, the mean settlement of the controlled points
    and the crest settlement. ``stop_at``: stop once the crest has settled by that (in H).
    ``stages``: crest settlements at which the points are kept (the first step reaching
    each)."""
    scene, cut = problem.scene, problem.parameters
    crest = crest_id(scene.points, cut)
    solver = gimpx.Solver(scene)
    rows: dict = {"N": [0.0], "mean_settlement": [0.0], "crest_settlement": [0.0],
                  "iterations": [0], "cuts": [0], "failure": None}
    kept: list = []
    pending = list(stages)
    t0 = time.perf_counter()
    try:
        for k, target in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(target), k)
            p = solver.points
            rows["N"].append(solver.load_factor * N_MAX)
            rows["mean_settlement"].append(float(solver.path))  # the controlled measure
            settle = -float(p.displacement[p.ids == crest, 1].sum())
            rows["crest_settlement"].append(settle)
            rows["iterations"].append(record.iterations)
            rows["cuts"].append(record.cuts)
            while pending and settle >= pending[0]:
                kept.append((pending.pop(0), k, p.copy()))
            if stop_at is not None and settle >= stop_at:
                break
    except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
        rows["failure"] = failure_reason(exc)
    finally:
        solver.close()
    rows["time"] = time.perf_counter() - t0
    rows["kept"] = kept
    return rows


def frozen_collapse_load(points, ids: np.ndarray, threshold: float, steps: int = 12,
                         d_settle: float = 0.01) -> float:
    """The collapse load gamma H / c_u of a deformed shape: its points (positions, domains,
    volumes, masses) loaded again from a stress-free state, small strain with fixed points,
    under the indirect control of the same points' mean settlement; the last step's load
    (the plateau)."""
    frozen = gimpx.MaterialPoints(x=points.x.copy(), half_width=points.half_width.copy(),
                                  volume=points.volume.copy(), mass=points.mass.copy(),
                                  ids=points.ids.copy())
    problem = problems.vertical_cut(10, 1, 5, [gimpx.SmallSupportExtension(threshold)], E=1e3)
    scene = problem.scene
    scene.points = frozen
    scene.move_points = False
    scene.loading = gimpx.Loading(steps=steps, control=control(ids, steps * d_settle))
    scene.solver.line_search = LINE_SEARCH
    history = scene.run().history
    return history[-1].load_factor * N_MAX


def main(out: str | Path = "results/cut_flow", screenshot: bool = True,
         images: str | Path | None = None) -> dict:
    out = problems.prepare(out)
    started = provenance()
    stages = (0.1, 0.2, 0.3)
    problem, ids = flow_problem()
    flow = follow(problem, ids, stop_at=0.3, stages=stages)
    print(f"flow: crest settlement {flow['crest_settlement'][-1]:.3f} H after "
          f"{len(flow['N']) - 1} steps, {flow['time']:.0f} s; failure: {flow['failure']}")
    linear_problem, linear_ids = flow_problem(finite=False, threshold=0.01)
    linear = follow(linear_problem, linear_ids)
    result: dict = {"demo": "cut_flow", "cells_per_H": 10, "empty_cells": 5,
                    "E_over_c_u": 1e3, "threshold": THRESHOLD, "line_search": LINE_SEARCH,
                    "upper_bound_chen": UPPER_BOUND, "exact_about": EXACT_ABOUT}
    peak = flow["N"][1]
    result["flow"] = {
        "steps": len(flow["N"]) - 1, "time_s": flow["time"], "failure": flow["failure"],
        "N": flow["N"], "crest_settlement": flow["crest_settlement"],
        "mean_settlement": flow["mean_settlement"], "iterations": flow["iterations"],
        "cuts": flow["cuts"], "N_first_step": peak,
        "crest_settlement_final": flow["crest_settlement"][-1],
        "N_final": flow["N"][-1], "N_min_after_first": min(flow["N"][1:]),
        "N_max": max(flow["N"][1:])}
    plateau = linear["N"][1:]
    result["linear"] = {"N": linear["N"], "mean_settlement": linear["mean_settlement"],
                        "N_min": min(plateau[1:]), "N_max": max(plateau[1:]),
                        "mean_settlement_final": linear["mean_settlement"][-1],
                        "failure": linear["failure"]}
    result["stages"] = []
    for settle, k, points in flow["kept"]:
        row = {"crest_settlement_target": settle, "step": k,
               "crest_settlement": flow["crest_settlement"][k], "N_flow": flow["N"][k],
               "N_frozen_same_threshold": frozen_collapse_load(points, ids, THRESHOLD),
               "N_frozen_default_threshold": frozen_collapse_load(points, ids, 0.01)}
        row["flow_vs_frozen"] = row["N_flow"] / row["N_frozen_same_threshold"] - 1.0
        row["frozen_vs_linear_plateau"] = (row["N_frozen_default_threshold"]
                                           / result["linear"]["N_max"] - 1.0)
        result["stages"].append(row)
        print(f"stage crest {row['crest_settlement']:.3f} H: flow {row['N_flow']:.3f}, frozen "
              f"shape {row['N_frozen_same_threshold']:.3f} (threshold {THRESHOLD}), "
              f"{row['N_frozen_default_threshold']:.3f} (threshold 0.01)")
    names = [_curve(result, out / "cut_flow_curve.png")]
    if screenshot:
        from gimpx.plot import plot_points

        for settle, k, points in flow["kept"]:
            name = f"cut_flow_{int(round(100 * settle)):02d}.png"
            plotter = plot_points(points, field="eq_plastic_strain", screenshot=out / name,
                                  cmap="magma", window_size=(1100, 600),
                                  title=f"crest settlement {flow['crest_settlement'][k]:.2f} H, "
                                        f"gamma H / c_u = {flow['N'][k]:.2f}")
            plotter.close()
            names.append(name)
    save_results(out, "cut_flow", {"flow": result["flow"], "linear": result["linear"]})
    write_result(out, result, started)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(out / name, Path(images))
    return result


def _curve(result: dict, path: Path) -> str:
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    f, lin = result["flow"], result["linear"]
    ax.plot(f["crest_settlement"][1:], f["N"][1:], ".-", ms=4,
            label="finite strain, moving points (the flow)")
    ax.axhline(lin["N_max"], color="C1", lw=1.2,
               label=f"small strain, fixed points: {lin['N_max']:.3f} (to a mean settlement "
                     f"of {lin['mean_settlement_final']:.2f} H)")
    s = result["stages"]
    if s:
        ax.plot([r["crest_settlement"] for r in s], [r["N_frozen_same_threshold"] for r in s],
                "s", mfc="none", label=f"collapse load of the deformed shape (threshold "
                                       f"{result['threshold']})")
        ax.plot([r["crest_settlement"] for r in s],
                [r["N_frozen_default_threshold"] for r in s], "^", mfc="none",
                label="collapse load of the deformed shape (threshold 0.01)")
    ax.axhline(UPPER_BOUND, color="k", lw=0.8)
    ax.axhline(EXACT_ABOUT, color="k", lw=0.8, ls="--")
    ax.set_xlabel("crest settlement / H")
    ax.set_ylabel("gamma H / c_u")
    ax.set_title("vertical cut beyond collapse (h = H/10, 5 empty cells)")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
