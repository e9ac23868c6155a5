"""One linear-elastic load step of gimpx against DOLFINx's pattern and one assembly, by phase.

gimpx, as its solver runs a load step (the same calls, on the scene's own terms): locate and
weigh (``build_stencil`` into the arrays of the last round's stencil, as the solver builds a
load step's into the last step's, and the active nodes), the pattern (``StencilAssembler``:
the node pairs and, on one process, the PETSc AIJ matrix on gimpx's CSR arrays), the
material update (the internal-force term's ``evaluate``: the increment's gradient at the
points, the strain, the linear-elastic stress and tangent), the matrix values (``tangent`` +
``assemble_matrix``) and the residual (``residual``: the fused internal force). DOLFINx, on
the grid's own vector Q1 space: ``create_matrix`` of the linear-elastic form, one
``assemble_matrix`` (with ``zeroEntries`` and ``Mat.assemble``) and one ``assemble_vector``
of the residual form inner(sigma(u_h), eps(v)) dx, whose kernel evaluates grad u_h and sigma
itself, at the Gauss rule of 2^d points per cell: as many quadrature points as gimpx has
particles (2 per cell and axis). The linear solve is excluded on both sides.

Each repeat runs every phase of both sides once, in turn (a slow spell of the shared machine
then falls on both sides alike); the best process CPU time of each phase is kept, its spread
(max / min) recorded, with the load average. Every case runs in ``--processes`` fresh
processes (its peak memory is its own; ``--quick``: once, in this process), the cases in
turn: a process's memory layout moves every phase in it, by up to 2x here, so each phase's
best over all processes is kept, and each process's own ratio is recorded beside it. The
ratio is gimpx's step (the five phases) over DOLFINx's three. ``--keep-freed-memory`` runs
both sides with glibc serving large arrays from its heap (:mod:`gimpx.memory`, as ``gimpx run``
does), so that a phase's arrays reuse the pages of the last round's instead of fresh ones.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    block_scene,
    child_main,
    dolfinx_elastic_forms,
    git_revision,
    interleaved_cpu_times,
    keep_freed_memory_or_fail,
    machine_info,
    parser,
    run_measurement,
    save,
    set_threads,
    warm_up,
)

NAME = "elastic_step_vs_dolfinx"
TARGETS = {"mpm": 1.0, "ugimp": 1.5}  # gimpx step / DOLFINx pattern + one assembly
FULL = [(2, 500, "mpm"), (2, 500, "ugimp"), (3, 32, "mpm"), (3, 32, "ugimp")]
QUICK = [(2, 64, "mpm"), (2, 64, "ugimp"), (3, 10, "mpm"), (3, 10, "ugimp")]
GIMPX_PHASES = ("stencil", "pattern", "material", "matrix", "residual")
DOLFINX_PHASES = ("create_matrix", "matrix", "vector")
PPC = 2  # points per cell and axis; DOLFINx's Gauss rule of degree 2 has 2 per axis too


def measure(spec: dict) -> dict:
    """One case: every phase of both sides (run in a child process in the full study)."""
    import os

    import numba

    import gimpx
    from gimpx._dolfinx import PETSc, dolfinx
    from gimpx.assembly import StencilAssembler
    from gimpx.terms.base import Iterate, Residual, StepData, Tangent

    set_threads(spec.get("threads"))
    keep_freed_memory_or_fail(bool(spec.get("keep_freed_memory")))
    warm_up()
    dim, cells, scheme, repeats = spec["dim"], spec["cells"], spec["scheme"], spec["repeats"]
    scene = block_scene(dim, cells, points_per_cell=PPC, scheme=scheme)
    solver = gimpx.Solver(scene)
    grid, points, material = solver.grid, solver.points, solver.material
    (term,) = [t for t in solver.terms if t.name == "internal_force"]
    lam, mu = material.lame
    n_nodes = grid.space.dofmap.index_map.size_local + grid.space.dofmap.index_map.num_ghosts
    du = np.random.default_rng(0).standard_normal((n_nodes, dim)) * 1e-4
    out: dict = {"dim": dim, "cells": cells, "scheme": scheme, "points": points.count,
                 "dofs": n_nodes * dim, "numba_threads": numba.get_num_threads(),
                 "gimpx": {}, "dolfinx": {}, "load_average": {"start": list(os.getloadavg())}}

    # -- DOLFINx: the pattern and one assembly of matrix and residual --------------------------
    a_form, L_form, _ = dolfinx_elastic_forms(grid.space, lam, mu, 2 * PPC - 2, du.ravel())
    A = dolfinx.fem.petsc.create_matrix(a_form)
    b = dolfinx.fem.petsc.create_vector(grid.space)

    def dolfinx_matrix():
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, a_form)
        A.assemble()

    def dolfinx_vector():
        with b.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, L_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    # -- gimpx: the phases of one load step, as the solver calls them --------------------------
    held: dict = {}

    def locate():  # (into the arrays of the last round's stencil, as the solver does with
        # the last load step's: gimpx.build_stencil's ``recycle``)
        held["stencil"] = gimpx.build_stencil(grid, points, scheme,
                                              recycle=held.get("stencil"))
        held["active"] = held["stencil"].active_nodes(solver.scene.active_tolerance)

    locate()
    stencil, active = held.pop("stencil"), held["active"]  # (the step's own, kept)
    asm = StencilAssembler(grid, stencil)
    data = StepData(1, grid, points, stencil, active, material)
    data.assembler = asm
    for t in solver.terms:
        t.begin_step(data)
    it = Iterate(du)
    diagonal = np.zeros(asm.n_owned_nodes * dim)

    def matrix():
        k = Tangent()
        term.tangent(data, it, k)
        asm.assemble_matrix(k.displacement, diagonal)

    def norm(values):
        return asm.owned_norm(values, grid.comm)

    # every phase of both sides once per round, the rounds repeated (a slow spell of the
    # shared machine then falls on both sides alike)
    timed = interleaved_cpu_times({
        "dolfinx:create_matrix": lambda: dolfinx.fem.petsc.create_matrix(a_form).destroy(),
        "dolfinx:matrix": dolfinx_matrix,
        "dolfinx:vector": dolfinx_vector,
        "gimpx:stencil": locate,
        "gimpx:pattern": lambda: StencilAssembler(grid, stencil).destroy(),
        "gimpx:material": lambda: term.evaluate(data, it),
        "gimpx:matrix": matrix,
        "gimpx:residual": lambda: term.residual(data, it, Residual(asm.n_nodes, dim, norm)),
    }, repeats)
    d, g = out["dolfinx"], out["gimpx"]
    for key, record in timed.items():
        side, phase = key.split(":")
        (d if side == "dolfinx" else g)[phase] = record
    out["dolfinx_nnz"] = int(A.getInfo()["nz_used"])
    A.destroy()
    b.destroy()
    out["gimpx_nnz"] = int(asm.matrix.getInfo()["nz_used"])
    out["gimpx_csr"] = bool(asm.csr)
    asm.destroy()
    solver.close()

    out["load_average"]["end"] = list(os.getloadavg())
    return derive(out)


def derive(out: dict) -> dict:
    """The steps, ratios and shares of a case from its phases' best times (in place)."""
    g, d, scheme = out["gimpx"], out["dolfinx"], out["scheme"]
    gimpx_step = sum(g[k]["best"] for k in GIMPX_PHASES)
    dolfinx_step = sum(d[k]["best"] for k in DOLFINX_PHASES)
    # the elastic step as Newton runs it: two evaluations (at du = 0 and after the solve),
    # one matrix; a Newton solver on DOLFINx's forms assembles its residual twice as well
    gimpx_newton = gimpx_step + g["material"]["best"] + g["residual"]["best"]
    dolfinx_newton = dolfinx_step + d["vector"]["best"]
    out["gimpx_step"], out["dolfinx_step"] = gimpx_step, dolfinx_step
    out["ratio"] = {
        "step": gimpx_step / dolfinx_step,
        "step_two_residuals": gimpx_newton / dolfinx_newton,
        "pattern_plus_stencil": (g["pattern"]["best"] + g["stencil"]["best"])
        / d["create_matrix"]["best"],
        "pattern": g["pattern"]["best"] / d["create_matrix"]["best"],
        "matrix": g["matrix"]["best"] / d["matrix"]["best"],
        "material_plus_residual": (g["material"]["best"] + g["residual"]["best"])
        / d["vector"]["best"],
        "nonzeros": out["gimpx_nnz"] / out["dolfinx_nnz"],
    }
    gimpx_wall = sum(g[k]["wall_best"] for k in GIMPX_PHASES)
    dolfinx_wall = sum(d[k]["wall_best"] for k in DOLFINX_PHASES)
    out["gimpx_step_wall"], out["dolfinx_step_wall"] = gimpx_wall, dolfinx_wall
    out["ratio_wall"] = {"step": gimpx_wall / dolfinx_wall, **{
        k: g[k]["wall_best"] / d[v]["wall_best"]
        for k, v in (("pattern", "create_matrix"), ("matrix", "matrix"))}}
    out["ratio_per_phase"] = {k: g[k]["best"] / dolfinx_step for k in GIMPX_PHASES}
    out["share_of_gimpx_step"] = {k: g[k]["best"] / gimpx_step for k in GIMPX_PHASES}
    out["target"] = TARGETS[scheme]
    out["met"] = out["ratio"]["step"] <= TARGETS[scheme]
    return out


def merge_processes(runs: list[dict]) -> dict:
    """One case measured in several fresh processes: each phase's best over all of them
    (its times concatenated), the ratios of those bests, and each process's own step ratio
    (``ratio_by_process``; their max / min is ``ratio_spread``). A process's memory layout
    moves the time of every phase in it together, by up to 2x on this machine, so the best
    over processes is the steadier estimate."""
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return runs[0]
    out = json.loads(json.dumps(ok[0]))
    for side in ("gimpx", "dolfinx"):
        for phase in out[side]:
            records = [r[side][phase] for r in ok]
            times = [t for rec in records for t in rec["all"]]
            walls = [t for rec in records for t in rec["wall_all"]]
            out[side][phase] = {"best": min(times), "spread": max(times) / min(times),
                                "all": times, "wall_best": min(walls), "wall_all": walls}
    out["processes"] = len(ok)
    out["ratio_by_process"] = [r["ratio"]["step"] for r in ok]
    out["ratio_spread"] = max(out["ratio_by_process"]) / min(out["ratio_by_process"])
    out["load_average"] = {"start": ok[0]["load_average"]["start"],
                           "end": ok[-1]["load_average"]["end"],
                           "by_process": [r["load_average"] for r in ok]}
    out["peak_rss_mib"] = max(r["peak_rss_mib"] for r in ok)
    if len(ok) < len(runs):
        out["failed_processes"] = [r["error"] for r in runs if "error" in r]
    return derive(out)


def _key(row: dict) -> tuple:
    """(dim, cells, scheme) of a result row (or of a failed one's spec)."""
    r = row.get("spec", row) if "error" in row else row
    return (r["dim"], r["cells"], r["scheme"])


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if child_main(argv, measure):
        return {}
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--processes", type=int, default=3,
                   help="fresh processes per case (the phases' best over all of them)")
    p.add_argument("--only", default=None,
                   help="run only the cases of this scheme and/or dimension, e.g. 'ugimp', "
                        "'3', '2:mpm'")
    p.add_argument("--keep-freed-memory", action="store_true",
                   help="serve large arrays from glibc's heap and keep freed memory "
                        "(gimpx.memory.keep_freed_memory, as `gimpx run` does); default: "
                        "the allocator's defaults, as a library caller gets")
    p.add_argument("--merge", action="store_true",
                   help="keep the rows of the existing result file for the cases not run now "
                        "(to run the full sizes one case per invocation)")
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    cases = QUICK if args.quick else FULL
    if args.only:
        want = args.only.split(":")
        cases = [c for c in cases if all(w in (str(c[0]), c[2]) for w in want)]
    runs: dict[tuple, list[dict]] = {c: [] for c in cases}
    for _ in range(1 if args.quick else max(1, args.processes)):
        for dim, cells, scheme in cases:  # (the cases in turn: a slow spell hits them alike)
            spec = {"dim": dim, "cells": cells, "scheme": scheme, "repeats": args.repeats,
                    "threads": args.threads, "keep_freed_memory": args.keep_freed_memory}
            runs[(dim, cells, scheme)].append(
                run_measurement(Path(__file__), measure, spec, in_process=args.quick))
    rows = []
    for dim, cells, scheme in cases:
        row = merge_processes(runs[(dim, cells, scheme)])
        row["gimpx_revision"] = git_revision()
        row["command"] = "python benchmarks/elastic_step_vs_dolfinx.py " + " ".join(argv)
        rows.append(row)
        if "error" in row:
            print(f"{dim}D {scheme:5s}: FAILED {row['error']}", flush=True)
            continue
        g, d, r = row["gimpx"], row["dolfinx"], row["ratio"]
        print(f"{dim}D {scheme:5s} {row['points']:8d} points: gimpx step "
              f"{row['gimpx_step']:.3f} s (" + ", ".join(
                  f"{k} {g[k]['best']:.3f}" for k in GIMPX_PHASES) + f"); DOLFINx "
              f"{row['dolfinx_step']:.3f} s (" + ", ".join(
                  f"{k} {d[k]['best']:.3f}" for k in DOLFINX_PHASES) + f"): {r['step']:.2f}x "
              f"(target <= {row['target']:.1f}x: {'met' if row['met'] else 'NOT met'}; "
              f"two residuals {r['step_two_residuals']:.2f}x; per process "
              + ", ".join(f"{x:.2f}x" for x in row.get("ratio_by_process", [r["step"]]))
              + "), peak "
              f"{row['peak_rss_mib']:.0f} MiB", flush=True)
    if args.merge and (args.out / f"{NAME}.json").exists():
        ran = {_key(r) for r in rows}
        old = json.loads((args.out / f"{NAME}.json").read_text())["results"]["rows"]
        rows = [r for r in old if _key(r) not in ran] + rows
        order = {c: i for i, c in enumerate(QUICK + FULL)}
        rows.sort(key=lambda r: order.get(_key(r), len(order)))
    summary = [{"dim": r["dim"], "scheme": r["scheme"], "points": r["points"],
                "ratio": r["ratio"]["step"], "ratio_wall": r["ratio_wall"]["step"],
                "ratio_per_phase": r["ratio_per_phase"], "target": r["target"],
                "met": r["met"], "load_average": r["load_average"],
                "gimpx_revision": r.get("gimpx_revision")}
               for r in rows if "error" not in r]
    save(args.out, NAME, machine,
         {"cases": cases, "repeats": args.repeats, "points_per_cell": PPC,
          "quadrature_degree": 2 * PPC - 2, "targets": TARGETS,
          "material": "LinearElastic(E = 1e6, nu = 0.3): a tangent shared by all points",
          "gimpx_phases": list(GIMPX_PHASES), "dolfinx_phases": list(DOLFINX_PHASES),
          "processes": 1 if args.quick else args.processes,
          "allocator": ("glibc keeping freed memory (gimpx.memory.keep_freed_memory)"
                        if args.keep_freed_memory else "the C library's defaults"),
          "measure": "best process CPU time of the repeats over all processes; spread = max"
                     " / min",
          "command": "python benchmarks/elastic_step_vs_dolfinx.py " + " ".join(argv)},
         {"rows": rows, "summary": summary})
    return {"rows": rows, "summary": summary}


if __name__ == "__main__":
    main()
