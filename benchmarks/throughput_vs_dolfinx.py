"""Assembly throughput: gimpx's particle assembly against DOLFINx's compiled assembly.

Both assemble into the same space (the grid's own DOLFINx vector Q1 space, ``grid.space``) on
the same grid, with the same number of integration points: gimpx with N = cells x ppc^d
material points, DOLFINx with the linear-elastic UFL form inner(sigma(u), eps(v)) dx at the
Gauss rule of ppc^d points per cell (quadrature degree 2 ppc - 2). Per size, in one fresh
process (so the peak memory is that size's alone), best of ``repeats``:

* pattern (once per load step): gimpx ``StencilAssembler`` (numbering + COO preallocation)
  against DOLFINx ``create_matrix`` (sparsity pattern + preallocation); gimpx's locate/weigh
  (``build_stencil``) is reported beside it;
* matrix values (once per Newton iteration): gimpx ``group_stiffness`` (the group sums written
  straight onto the unique node pairs of the COO value array) + ``assemble_matrix`` (the
  diagonal, setValuesCOO) against DOLFINx ``zeroEntries`` + ``assemble_matrix`` +
  ``Mat.assemble``;
* residual (once per Newton iteration): gimpx ``particle_force`` + ``assemble_vector`` (the
  solver's calls) against DOLFINx ``assemble_vector`` of the residual form (which also
  evaluates grad u and sigma in its kernel; gimpx's strain-at-points and stress update are
  reported as "residual_inclusive"); the fused ``StencilAssembler.internal_force`` (the same
  sum in one pass) as "residual_fused".

MPM has 2^d-node stencils (the Q1 element's own), uGIMP 3^d-node stencils.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    best_wall_cpu,
    child_main,
    dolfinx_elastic_forms,
    fit_exponent,
    machine_info,
    parser,
    plt,
    run_measurement,
    save,
    set_threads,
)

NAME = "throughput_vs_dolfinx"
TARGETS = {"mpm": 1.0, "ugimp": 2.0}  # gimpx time / DOLFINx time, per Newton iteration
FULL = {2: (64, 128, 256, 512), 3: (8, 16, 24, 32)}
QUICK = {2: (32, 64), 3: (6, 10)}


def quadrature_degree(points_per_axis: int) -> int:
    """The degree whose Gauss-Jacobi rule on quadrilaterals/hexahedra has ``points_per_axis``
    points per axis (basix uses (degree + 2) // 2 points per axis)."""
    return max(2 * points_per_axis - 2, 0)


def measure(spec: dict) -> dict:
    """One size: gimpx and DOLFINx assembly timings (run in a child process)."""
    import basix
    import numba

    from gimpx._dolfinx import PETSc, dolfinx
    from gimpx.assembly import StencilAssembler, particle_force
    from gimpx.grid import BackgroundGrid
    from gimpx.kinematics import pad3
    from gimpx.materials import LinearElastic
    from gimpx.points import MaterialPoints
    from gimpx.stencil import build_stencil

    dim, cells, ppc, repeats = spec["dim"], spec["cells"], spec["ppc"], spec["repeats"]
    grid = BackgroundGrid.box([0.0] * dim, [1.0] * dim, [cells] * dim)
    points = MaterialPoints.seed(grid, ppc, 1.0)
    n = points.count
    material = LinearElastic(1.0, 0.3)
    lam, mu = material.lame
    rng = np.random.default_rng(0)
    n_nodes = grid.space.dofmap.index_map.size_local
    du = rng.standard_normal((n_nodes, dim)) * 1e-3
    out: dict = {"dim": dim, "cells": cells, "ppc": ppc, "points": n,
                 "dofs": n_nodes * dim, "gimpx": {}, "dolfinx": {}}

    # -- DOLFINx -------------------------------------------------------------------------------
    V = grid.space
    q = quadrature_degree(ppc)
    cell = basix.CellType.quadrilateral if dim == 2 else basix.CellType.hexahedron
    n_q = basix.make_quadrature(cell, q)[0].shape[0]
    assert n_q == ppc**dim, (n_q, ppc, dim)
    t0 = time.perf_counter()
    a_form, L_form, _ = dolfinx_elastic_forms(V, lam, mu, q, du.ravel())
    out["dolfinx"]["form_compile"] = time.perf_counter() - t0

    def timed(where: dict, key: str, fn):
        """Best wall and CPU time of ``fn`` into where[key], where[key + '_cpu']."""
        where[key], where[key + "_cpu"], result = best_wall_cpu(fn, repeats)
        return result

    d = out["dolfinx"]

    def dolfinx_pattern():
        A = dolfinx.fem.petsc.create_matrix(a_form)
        A.destroy()

    timed(d, "pattern", dolfinx_pattern)
    A = dolfinx.fem.petsc.create_matrix(a_form)

    def dolfinx_matrix():
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, a_form)
        A.assemble()

    timed(d, "matrix", dolfinx_matrix)
    b = dolfinx.fem.petsc.create_vector(V)

    def dolfinx_vector():
        with b.localForm() as bl:
            bl.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, L_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    timed(d, "residual", dolfinx_vector)
    d["nnz"] = int(A.getInfo()["nz_used"])

    # -- gimpx ---------------------------------------------------------------------------------
    scheme = spec["scheme"]
    g = out["gimpx"]
    stencil = timed(g, "locate_basis", lambda: build_stencil(grid, points, scheme))
    g["nodes_per_point"] = stencil.nodes_per_point

    def gimpx_pattern():
        asm = StencilAssembler(grid, stencil)
        asm.destroy()

    timed(g, "pattern", gimpx_pattern)
    asm = StencilAssembler(grid, stencil)
    starts, values = getattr(asm, "group_starts", None), getattr(asm, "_values", None)
    g["groups"] = None if starts is None else int(starts.size - 1)
    g["coo_entries"] = None if values is None else int(values.size)
    grad = stencil.gradient(du)
    response = material.update_elastic(pad3(0.5 * (grad + grad.transpose(0, 2, 1))), {}, dim)
    tangent, stress = response.tangent, response.stress
    diagonal = np.zeros(asm.n_owned_nodes * dim)
    volume = points.volume

    k_local = timed(g, "group_stiffness",
                    lambda: asm.group_stiffness(stencil.gradients, tangent, volume))
    timed(g, "set_values", lambda: asm.assemble_matrix(k_local, diagonal))

    def gimpx_matrix():
        asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent, volume), diagonal)

    timed(g, "matrix", gimpx_matrix)
    g["nnz"] = int(asm.matrix.getInfo()["nz_used"])
    threads = numba.get_num_threads()
    g["numba_threads"] = threads
    numba.set_num_threads(1)
    timed(g, "group_stiffness_1thread",
          lambda: asm.group_stiffness(stencil.gradients, tangent, volume))
    numba.set_num_threads(threads)
    per_point = np.ascontiguousarray(np.broadcast_to(tangent, (n, *tangent.shape[1:])))
    timed(g, "group_stiffness_per_point_tangent",
          lambda: asm.group_stiffness(stencil.gradients, per_point, volume))
    per_point = None  # free it before the residual timings
    timed(g, "particle_force", lambda: particle_force(stencil.gradients, stress, volume))

    def gimpx_residual():
        return asm.assemble_vector(particle_force(stencil.gradients, stress, volume))

    timed(g, "residual", gimpx_residual)
    if hasattr(asm, "internal_force"):
        timed(g, "residual_fused",
              lambda: asm.internal_force(stencil.gradients, stress, volume))

    def gimpx_residual_inclusive():
        gr = stencil.gradient(du)
        s = material.update(pad3(0.5 * (gr + gr.transpose(0, 2, 1))), {}, dim).stress
        return asm.assemble_vector(particle_force(stencil.gradients, s, volume))

    timed(g, "residual_inclusive", gimpx_residual_inclusive)
    asm.destroy()
    A.destroy()
    b.destroy()
    return out


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if child_main(argv, measure):
        return {}
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--ppc", type=int, default=2, help="points per cell and axis (default 2)")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    rows = []
    for dim in (2, 3):
        for scheme in ("mpm", "ugimp"):
            for cells in sizes[dim]:
                spec = {"dim": dim, "cells": cells, "ppc": args.ppc, "scheme": scheme,
                        "repeats": args.repeats}
                r = run_measurement(Path(__file__), measure, spec,
                                    in_process=args.quick)
                r["scheme"] = scheme
                rows.append(r)
                if "error" in r:
                    print(f"{dim}D {scheme:5s} {cells:4d} cells: FAILED {r['error']}")
                    continue
                _ratios(r)
                q = r["ratio"]
                print(f"{dim}D {scheme:5s} N = {r['points']:8d}: per iteration "
                      f"{q['per_iteration']:.2f}x DOLFINx (CPU {q['cpu_per_iteration']:.2f}x; "
                      f"matrix {q['matrix']:.2f}x, {q['matrix_per_nonzero']:.2f}x per nonzero, "
                      f"residual {q['residual']:.2f}x; fused residual {q['residual_fused']:.2f}x "
                      f"-> {q['per_iteration_fused']:.2f}x), pattern {q['pattern']:.1f}x (+ locate "
                      f"{r['gimpx']['locate_basis']:.3f} s), nonzeros {q['nonzeros']:.2f}x, "
                      f"peak {r['peak_rss_mib']:.0f} MiB")
    summary = _summary(rows)
    for line in summary["lines"]:
        print(line)
    _figure(rows, args.out / f"{NAME}.png")
    save(args.out, NAME, machine,
         {"ppc": args.ppc, "repeats": args.repeats, "sizes": {str(k): v for k, v in
                                                              sizes.items()},
          "quadrature_degree": quadrature_degree(args.ppc), "targets": TARGETS,
          "material": "linear elastic E = 1, nu = 0.3 (shared tangent)"},
         {"rows": rows, "summary": summary})
    return {"rows": rows, "summary": summary}


def _ratios(r: dict) -> None:
    g, d = r["gimpx"], r["dolfinx"]
    per_it_g = g["matrix"] + g["residual"]
    per_it_d = d["matrix"] + d["residual"]
    fused = g.get("residual_fused", g["residual"])
    r["ratio"] = {
        "matrix": g["matrix"] / d["matrix"],
        "residual_fused": fused / d["residual"],
        "per_iteration_fused": (g["matrix"] + fused) / per_it_d,
        "residual": g["residual"] / d["residual"],
        "residual_inclusive": g["residual_inclusive"] / d["residual"],
        "per_iteration": per_it_g / per_it_d,
        "pattern": g["pattern"] / d["pattern"],
        "pattern_with_locate": (g["pattern"] + g["locate_basis"]) / d["pattern"],
        "matrix_1thread": (g["matrix"] - g["group_stiffness"] + g["group_stiffness_1thread"])
        / d["matrix"],
        "matrix_per_nonzero": (g["matrix"] / g["nnz"]) / (d["matrix"] / d["nnz"]),
        "cpu_matrix": g["matrix_cpu"] / d["matrix_cpu"],
        "cpu_residual": g["residual_cpu"] / d["residual_cpu"],
        "cpu_per_iteration": (g["matrix_cpu"] + g["residual_cpu"])
        / (d["matrix_cpu"] + d["residual_cpu"]),
        "cpu_pattern": g["pattern_cpu"] / d["pattern_cpu"],
        "nonzeros": g["nnz"] / d["nnz"],
    }
    n = r["points"]
    r["ns_per_point"] = {
        "gimpx_matrix": 1e9 * g["matrix"] / n, "dolfinx_matrix": 1e9 * d["matrix"] / n,
        "gimpx_residual": 1e9 * g["residual"] / n, "dolfinx_residual": 1e9 * d["residual"] / n,
        "gimpx_pattern": 1e9 * g["pattern"] / n, "dolfinx_pattern": 1e9 * d["pattern"] / n,
    }


def _summary(rows: list[dict]) -> dict:
    lines, table = [], []
    for dim in (2, 3):
        for scheme in ("mpm", "ugimp"):
            ok = [r for r in rows if r.get("dim", r.get("spec", {}).get("dim")) == dim
                  and r["scheme"] == scheme and "error" not in r]
            if not ok:
                continue
            big = ok[-1]
            target = TARGETS[scheme]
            entry = {
                "dim": dim, "scheme": scheme, "largest_points": big["points"],
                "per_iteration_ratio": big["ratio"]["per_iteration"],
                "per_iteration_fused_ratio": big["ratio"]["per_iteration_fused"],
                "matrix_ratio": big["ratio"]["matrix"],
                "residual_ratio": big["ratio"]["residual"],
                "pattern_ratio": big["ratio"]["pattern"],
                "cpu_per_iteration_ratio": big["ratio"]["cpu_per_iteration"],
                "matrix_per_nonzero_ratio": big["ratio"]["matrix_per_nonzero"],
                "nonzeros_ratio": big["ratio"]["nonzeros"],
                "seconds": {"gimpx_matrix": big["gimpx"]["matrix"],
                            "gimpx_residual": big["gimpx"]["residual"],
                            "gimpx_residual_fused": big["gimpx"].get("residual_fused"),
                            "gimpx_pattern": big["gimpx"]["pattern"],
                            "gimpx_locate_basis": big["gimpx"]["locate_basis"],
                            "dolfinx_matrix": big["dolfinx"]["matrix"],
                            "dolfinx_residual": big["dolfinx"]["residual"],
                            "dolfinx_pattern": big["dolfinx"]["pattern"]},
                "target": target, "met": big["ratio"]["per_iteration"] <= target,
                "exponent_gimpx_matrix": fit_exponent([r["points"] for r in ok],
                                                      [r["gimpx"]["matrix"] for r in ok]),
                "exponent_dolfinx_matrix": fit_exponent([r["points"] for r in ok],
                                                        [r["dolfinx"]["matrix"] for r in ok]),
            }
            table.append(entry)
            lines.append(
                f"{dim}D {scheme:5s} at N = {big['points']}: per Newton iteration "
                f"{entry['per_iteration_ratio']:.2f}x DOLFINx (CPU time "
                f"{entry['cpu_per_iteration_ratio']:.2f}x; target <= {target:.1f}x: "
                f"{'met' if entry['met'] else 'NOT met'}; with the fused residual "
                f"{entry['per_iteration_fused_ratio']:.2f}x); pattern per load step "
                f"{entry['pattern_ratio']:.2f}x")
    return {"table": table, "lines": lines}


def _figure(rows: list[dict], path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    styles = {("mpm", 2): "o-", ("ugimp", 2): "s-", ("mpm", 3): "o--", ("ugimp", 3): "s--"}
    for (scheme, dim), style in styles.items():
        ok = [r for r in rows if "error" not in r and r["dim"] == dim and r["scheme"] == scheme]
        if not ok:
            continue
        n = np.array([r["points"] for r in ok])
        label = f"{scheme} {dim}D"
        axes[0].loglog(n, [r["ns_per_point"]["gimpx_matrix"] for r in ok], style,
                       label=f"gimpx {label}")
        axes[0].loglog(n, [r["ns_per_point"]["dolfinx_matrix"] for r in ok], style,
                       color="k", alpha=0.5, label=f"DOLFINx {dim}D" if scheme == "mpm" else None)
        axes[1].semilogx(n, [r["ratio"]["per_iteration"] for r in ok], style, label=label)
        axes[2].semilogx(n, [r["ratio"]["pattern"] for r in ok], style, label=label)
    for ax, target in ((axes[1], TARGETS), ):
        ax.axhline(target["mpm"], color="C0", lw=0.8, ls=":", label="MPM target")
        ax.axhline(target["ugimp"], color="C1", lw=0.8, ls=":", label="uGIMP target")
    axes[0].set_title("matrix values per Newton iteration")
    axes[0].set_ylabel("ns per point")
    axes[1].set_title("per Newton iteration (matrix + residual)")
    axes[1].set_ylabel("gimpx time / DOLFINx time")
    axes[2].set_title("pattern, once per load step")
    axes[2].set_ylabel("StencilAssembler / create_matrix")
    for ax in axes:
        ax.set_xlabel("points N (= quadrature points)")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
