"""A body inside a larger grid: collapse loads with empty cells around the material.

The vertical cut in undrained clay (von Mises, perfect plasticity, uGIMP; demos/slope_collapse.py)
and the smooth strip footing (demos/strip_footing.py) on grids that end at the material's free
surfaces (fitted) and on grids with empty cells in front of the face and above the top, with
no stabilisation, the face ghost penalty, or the extension of small-support nodes
(gimpx.SmallSupportExtension). Writes benchmarks/results/empty_cells.json:

    PYTHONPATH=$PWD python benchmarks/empty_cells.py            # the full study
    PYTHONPATH=$PWD python benchmarks/empty_cells.py --quick    # h = H/10 cut only
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import gimpx
from gimpx import problems

HERE = Path(__file__).resolve().parent

N_MAX = problems.CUT_N_MAX  # gamma H / c_u at load factor 1 of the cut
PRANDTL = 2.0 + np.pi


def stabilisation(kind: str) -> list:
    """The effects of a stabilisation: "none" (nodes below 1e-8 of the largest support
    dropped: ``small_supports = "drop"``), "ghost<gamma>" or "extension"."""
    if kind == "none":
        return []
    if kind.startswith("ghost"):
        return [gimpx.GhostPenalty(float(kind[5:] or 0.1))]
    if kind == "extension":
        return [gimpx.SmallSupportExtension()]
    raise ValueError(kind)


def vertical_cut(cells_per_height: int = 10, points_per_cell: int = 1, empty: int = 0,
                 stab: str = "none", bbar: bool = False) -> problems.Problem:
    """The cut of :func:`gimpx.problems.vertical_cut` with a stabilisation and B-bar."""
    effects = stabilisation(stab) + ([gimpx.BBar()] if bbar else [])
    problem = problems.vertical_cut(cells_per_height, points_per_cell, empty, effects)
    problem.scene.small_supports = "drop" if stab == "none" else "extend"
    return problem


def collapse(problem: problems.Problem, settlement: float = 0.01) -> dict:
    """Load until the load exceeds the collapse load. Returns ``N``: gamma H / c_u at the last
    converged step before the crest (the top point next to the face) settles by more than
    ``settlement`` H (or before the run stops); ``N_last``: at the last converged step; the
    crest settlement of every step; why the run stopped. With moving points a mechanism that
    has run (a jump of the crest by a few per cent of H in one step) can find a new equilibrium
    in the changed geometry, so the last converged step may lie above the collapse load."""
    t0 = time.perf_counter()
    scene, cut = problem.scene, problem.parameters
    crest = int(np.argmin(np.linalg.norm(
        scene.points.x0 - [cut["face"], cut["height"]], axis=1)))
    crest_id = int(scene.points.ids[crest])
    solver = gimpx.Solver(scene)
    failure, loads, settlements = None, [0.0], [0.0]
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            solver.advance(float(lam), k)
            on = solver.points.ids == crest_id
            loads.append(float(lam) * N_MAX)
            settlements.append(-float(solver.points.displacement[on, 1].sum()))
    except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:  # collapse, or points lost
        failure = getattr(exc, "cause", str(exc))
    finally:
        solver.close()
    below = [n for n, u in zip(loads, settlements, strict=True) if u <= settlement * cut["height"]]
    return {"N": max(below), "N_last": loads[-1], "crest_settlement": settlements,
            "failure": failure, "time": time.perf_counter() - t0}


def footing(cells_per_half_width: int = 4, points_per_cell: int = 2, empty_rows: int = 0,
            stab: str = "none", bbar: bool = True, steps: int = 30) -> problems.Problem:
    """The smooth strip footing of :func:`gimpx.problems.strip_footing` with ``empty_rows``
    rows of cells above the soil surface."""
    problem = problems.strip_footing(cells_per_half_width, points_per_cell, steps=steps)
    scene = problem.scene
    h = problem.parameters["h"]
    g = scene.grid
    lx, ly = g.upper[0], -g.lower[1]
    grid = gimpx.BackgroundGrid.box([0.0, -ly], [lx, empty_rows * h],
                                    [int(g.cells[0]), int(g.cells[1]) + empty_rows])
    scene.points = gimpx.MaterialPoints.seed(grid, points_per_cell, 0.0,
                                             box=([0.0, -ly], [lx, 0.0]))
    scene.grid = grid
    scene.effects = [*scene.effects, *stabilisation(stab)]
    scene.small_supports = "drop" if stab == "none" else "extend"
    if bbar:
        scene.effects.append(gimpx.BBar())
    return problem


def footing_limit(problem: problems.Problem) -> dict:
    """q / c_u at the largest footing reaction, and why the run stopped (if it did)."""
    scene, FOOTING = problem.scene, problems.FOOTING
    t0 = time.perf_counter()
    solver = gimpx.Solver(scene)
    q, failure = [0.0], None
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            q.append(-record.reactions[FOOTING][1] / (0.5 * problem.parameters["B"]))
    except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
        failure = getattr(exc, "cause", str(exc))
    finally:
        solver.close()
    return {"q": max(q), "error": max(q) / PRANDTL - 1.0, "steps": len(q) - 1,
            "failure": failure, "time": time.perf_counter() - t0}


def column_with_a_sliver(delta: float, stab: str, cells: int = 10) -> gimpx.Scene:
    """The unit-modulus column of tests/test_ghost_penalty.py whose top cell holds a layer of
    points covering the fraction delta of it, loaded by a unit point load on that layer."""
    from gimpx.problems import self_weight_column

    scene = self_weight_column(2, cells)
    h = 10.0 / cells
    base = scene.points.select(scene.points.x[:, 1] < 10.0 - h)
    y = 10.0 - h + 0.5 * delta * h
    sliver = gimpx.MaterialPoints(
        x=[[0.25 * h, y], [0.75 * h, y]], half_width=[[0.25 * h, 0.5 * delta * h]] * 2,
        volume=0.5 * h * delta * h, mass=0.0)
    scene.points = gimpx.MaterialPoints.concatenate([base, sliver])
    scene.points.mass[:] = 0.0
    scene.material = gimpx.LinearElastic(1.0, 0.0)
    scene.effects[0] = gimpx.PointLoad([0.0, -1.0], ids=[scene.points.count - 1])
    scene.effects += stabilisation(stab)
    scene.small_supports = "drop" if stab == "none" else "extend"
    return scene


def first_condition_number(scene: gimpx.Scene) -> float:
    """The 2-norm condition number of the first Newton matrix (constrained rows and columns
    replaced by the identity), from its singular values."""
    from gimpx.solver.newton import LinearSolver

    conditions = []
    original = LinearSolver.solve

    def spy(self, asm, matrix, dofs, remaining, rows, *args):
        copy = matrix.copy()
        copy.zeroRowsColumns(rows, 1.0)
        sv = np.linalg.svd(copy.convert("dense").getDenseArray(), compute_uv=False)
        conditions.append(float(sv.max() / sv.min()))
        copy.destroy()
        return original(self, asm, matrix, dofs, remaining, rows, *args)

    LinearSolver.solve = spy
    try:
        solver = gimpx.Solver(scene)
        solver.run()
        solver.close()
    finally:
        LinearSolver.solve = original
    return conditions[0]


def column_errors(scheme: str, finite: bool, E: float = 2e4, steps: int = 4) -> dict:
    """The stress error of the self-weight column (:func:`gimpx.problems.column_problem`,
    2D, 10 cells, 2x2 points per cell) against the closed form, on the fitted grid (it ends
    at the column's top) and with two empty cells above, with the default stabilisation
    (the extension) and without (``small_supports = "drop"``). E = 2e4 settles the top by
    rho g l0^2 / (2 E) = 2 cells, so that the top cells empty and their nodes' supports
    become small on both grids."""
    from gimpx.problems import column_error, column_problem

    out = {}
    for stab in ("extend", "drop"):
        for headroom in (0, 2):
            problem = column_problem(2, 10, steps=steps, E=E, scheme=scheme, headroom=headroom)
            if finite:
                problem.scene.effects.append(gimpx.FiniteStrain())
            problem.scene.small_supports = stab
            problem.scene.run()
            out[f"{stab}_headroom{headroom}"] = column_error(problem)
    return out


def flow_profile(threshold: float = 0.01, line_search: int = 0, d_settle: float = 0.01,
                 steps: int = 40) -> dict:
    """Why the cut's flow beyond collapse stops (demos/cut_flow.py's scene, finite strain,
    E / c_u = 1e3, 5 empty cells, indirect control of the mean settlement of the top points
    within 0.5 H of the face): the run until it stops; the relative residual of the first
    iterate of every converged step (the out-of-balance force of the moved points, before
    any increment); and for the step that fails, at the tangents of its first attempt's
    first three Newton solves, the three smallest singular values of the reduced matrix
    (constrained rows and columns as the identity; the exact zeros of inactive and mapped
    rows left out) with the grid
    nodes, supports (in h^d) and weights of their largest components."""
    from demos.cut_flow import flow_problem
    from gimpx.solver.newton import LinearSolver

    problem, ids = flow_problem(threshold=threshold, steps=steps, d_settle=d_settle,
                                line_search=line_search)
    scene = problem.scene
    X = scene.grid.space.tabulate_dof_coordinates()[:, :2]
    full = float(np.prod(scene.grid.spacing))
    attempt: dict = {"solves": []}
    original = LinearSolver.solve
    holder: dict = {}

    def spy(self, asm, matrix, dofs, remaining, rows, *args):
        if len(attempt["solves"]) < 3:
            copy = matrix.copy()
            copy.zeroRowsColumns(rows, 1.0)
            A = copy.convert("dense").getDenseArray()
            copy.destroy()
            _, sv, vt = np.linalg.svd(A)
            keep = np.flatnonzero(sv > 1e-8 * sv[0])
            support = holder["solver"]._attempt.stencil.node_volume / full
            modes = []
            for j in keep[-3:][::-1]:
                v = np.linalg.norm(vt[j].reshape(-1, 2), axis=1)
                top = np.argsort(v)[::-1][:5]
                modes.append({"singular_value": float(sv[j]), "nodes": X[top].tolist(),
                              "support": support[top].tolist(), "weight": v[top].tolist()})
            attempt["solves"].append({"largest": float(sv[0]), "smallest": modes})
        return original(self, asm, matrix, dofs, remaining, rows, *args)

    solver = gimpx.Solver(scene)
    holder["solver"] = solver
    loads, failure, reached, first = [], None, 0.0, []
    LinearSolver.solve = spy
    try:
        for k, target in enumerate(scene.loading.factors(), start=1):
            attempt["solves"] = []
            record = solver.advance(float(target), k)
            loads.append(solver.load_factor * N_MAX)
            reached = float(solver.path)
            first.append(record.residuals[0])
    except (gimpx.ConvergenceError, gimpx.GimpxError) as exc:
        failure = getattr(exc, "cause", str(exc))
    finally:
        LinearSolver.solve = original
        solver.close()
    return {"threshold": threshold, "line_search": line_search, "d_settle": d_settle,
            "settlement_reached": reached, "N": loads, "failure": failure,
            "first_residuals": first,
            "failing_step_solves": attempt["solves"] if failure else None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the h = H/10 cut only")
    p.add_argument("--stabs", default="none,ghost0.1,ghost0.001,extension")
    p.add_argument("--again", action="store_true", help="recompute the stored cases")
    p.add_argument("--flow", action="store_true",
                   help="only the profile of the cut's flow beyond collapse")
    p.add_argument("--flow-case", type=int, default=None,
                   help="with --flow: only this case (0-3), e.g. to run them side by side "
                        "into separate --out files")
    p.add_argument("--out", default=str(HERE / "results" / "empty_cells.json"))
    args = p.parse_args()
    stabs = args.stabs.split(",")
    out = Path(args.out)
    results = json.loads(out.read_text()) if out.exists() else {}

    def record(key, make):
        if key in results and not args.again:
            return
        value = make()
        results[key] = value
        print(key, value, flush=True)  # noqa: T201
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=1))

    def conditions(stab: str) -> dict:
        deltas = (1.0, 1e-1, 1e-2, 1e-4) + (() if stab == "none" else (1e-6, 1e-8))
        return {f"{d:g}": first_condition_number(column_with_a_sliver(d, stab)) for d in deltas}

    if args.flow:
        cases = [("flow_profile_threshold0.01", (0.01, 0)),
                 ("flow_profile_threshold0.01_line_search", (0.01, 8)),
                 ("flow_profile_threshold0.01_d0.005", (0.01, 0, 0.005, 80)),
                 ("flow_profile_threshold0.2", (0.2, 0))]
        for k, (key, arguments) in enumerate(cases):
            if args.flow_case is None or args.flow_case == k:
                record(key, lambda a=arguments: flow_profile(*a))
        return
    for stab in ("none", "ghost0.1", "extension"):
        record(f"small_cut_condition_{stab}", lambda: conditions(stab))  # noqa: B023
    for scheme, finite in (("cpgimp", False), ("ugimp", True)):
        kin = "finite" if finite else "small"
        record(f"column_E2e4_{scheme}_{kin}",
               lambda: column_errors(scheme, finite))  # noqa: B023
    cuts = [(10, 1, False)] if args.quick else [(10, 1, False), (20, 1, False), (10, 2, True),
                                                 (20, 2, True)]
    for n, ppc, bbar in cuts:
        record(f"cut_n{n}_ppc{ppc}_fitted",
               lambda: collapse(vertical_cut(n, ppc, 0, "none", bbar)))  # noqa: B023
        for empty in (5, 10) if not args.quick else (5,):
            for stab in stabs:
                record(f"cut_n{n}_ppc{ppc}_empty{empty}_{stab}",
                       lambda: collapse(vertical_cut(n, ppc, empty, stab, bbar)))  # noqa: B023
    if args.quick:
        return
    record("footing_n4_fitted", lambda: footing_limit(footing(4, 2, 0)))
    for stab in stabs:
        record(f"footing_n4_empty2_{stab}", lambda: footing_limit(footing(4, 2, 2, stab)))  # noqa: B023


if __name__ == "__main__":
    main()
