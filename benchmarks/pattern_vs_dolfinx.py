"""The sparsity pattern of a load step against DOLFINx's ``create_matrix`` of the same space.

gimpx: ``StencilAssembler`` (the stencil groups, the node pairs by lattice arithmetic and, on
one process, the PETSc AIJ matrix on gimpx's CSR arrays: exact row lengths and column
indices); beside it the COO path that several processes (or constant blocks) use, and the
locate-and-weigh phase (``build_stencil``), compiled and as its numpy reference. DOLFINx:
``dolfinx.fem.petsc.create_matrix`` of the linear-elastic bilinear form on the grid's own
vector Q1 space (sparsity pattern and preallocation). Each measurement is repeated; the best
CPU time is kept and the spread (max / min) recorded, with the load average (a shared
machine). Ratios are gimpx / DOLFINx, measured in one run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    block_scene,
    cpu_times,
    machine_info,
    parser,
    save,
    set_threads,
    warm_up,
)

NAME = "pattern_vs_dolfinx"
FULL = [(2, 500, "mpm"), (2, 500, "ugimp"), (3, 32, "mpm"), (3, 32, "ugimp")]
QUICK = [(2, 64, "mpm"), (2, 64, "ugimp"), (3, 10, "mpm"), (3, 10, "ugimp")]


def measure(dim: int, cells: int, scheme: str, repeats: int) -> dict:
    import ufl

    import gimpx
    from gimpx._dolfinx import dolfinx
    from gimpx.assembly import StencilAssembler
    from gimpx.stencil import _local_stencil

    scene = block_scene(dim, cells, scheme=scheme)
    grid, points = scene.grid, scene.points
    V = grid.space
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    eps = lambda w: ufl.sym(ufl.grad(w))  # noqa: E731
    a_form = dolfinx.fem.form(ufl.inner(eps(u), eps(v)) * ufl.dx)
    a_max = float((points.half_width / grid.spacing).max())

    def dolfinx_pattern():
        dolfinx.fem.petsc.create_matrix(a_form).destroy()

    stencil = gimpx.build_stencil(grid, points, scheme)

    def gimpx_pattern():
        StencilAssembler(grid, stencil).destroy()

    one = np.array([[0]], dtype=np.int64), np.zeros((1, dim, dim))

    def gimpx_coo():  # one constant block of one node: the COO path
        StencilAssembler(grid, stencil, extra=one).destroy()

    out = {"dim": dim, "cells": cells, "scheme": scheme, "points": points.count,
           "dofs": int(V.dofmap.index_map.size_global * dim)}
    out["dolfinx_create_matrix"] = cpu_times(dolfinx_pattern, repeats)
    out["gimpx_pattern_csr"] = cpu_times(gimpx_pattern, repeats)
    out["gimpx_pattern_coo"] = cpu_times(gimpx_coo, max(1, repeats - 1))
    out["gimpx_locate_compiled"] = cpu_times(
        lambda: _local_stencil(grid, points, scheme, a_max, compiled=True), repeats)
    out["gimpx_locate_numpy"] = cpu_times(
        lambda: _local_stencil(grid, points, scheme, a_max, compiled=False), max(1, repeats - 1))
    out["gimpx_build_stencil"] = cpu_times(
        lambda: gimpx.build_stencil(grid, points, scheme), repeats)
    # the values of one Newton iteration into either matrix (pair blocks already formed)
    i = np.eye(dim)  # a shared isotropic tangent (lambda 0.6, mu 0.4)
    tangent = (0.6 * np.einsum("ij,kl->ijkl", i, i) + 0.4 * np.einsum("ik,jl->ijkl", i, i)
               + 0.4 * np.einsum("il,jk->ijkl", i, i))[None]
    for name, kwargs in (("csr", {}), ("coo", {"extra": one})):
        asm = StencilAssembler(grid, stencil, **kwargs)
        diagonal = np.zeros(asm.n_owned_nodes * dim)

        def set_values(asm=asm, diagonal=diagonal):
            blocks = asm.group_stiffness(stencil.gradients, tangent, points.volume)
            asm.assemble_matrix(blocks, diagonal)  # as the solver calls it

        out[f"gimpx_matrix_values_{name}"] = cpu_times(set_values, repeats)
        asm.destroy()
    A = dolfinx.fem.petsc.create_matrix(a_form)
    asm = StencilAssembler(grid, stencil)
    out["dolfinx_nnz"] = int(A.getInfo()["nz_allocated"])  # preallocated, not yet set
    out["gimpx_nnz"] = int(asm.pairs.size * dim * dim)
    A.destroy()
    asm.destroy()
    d = out["dolfinx_create_matrix"]["best"]
    out["ratio"] = {
        "pattern_csr": out["gimpx_pattern_csr"]["best"] / d,
        "pattern_coo": out["gimpx_pattern_coo"]["best"] / d,
        "pattern_csr_plus_locate": (out["gimpx_pattern_csr"]["best"]
                                    + out["gimpx_build_stencil"]["best"]) / d,
        "pattern_csr_per_nonzero": (out["gimpx_pattern_csr"]["best"] / out["gimpx_nnz"])
        / (d / out["dolfinx_nnz"]),
        "locate_numpy_over_compiled": out["gimpx_locate_numpy"]["best"]
        / out["gimpx_locate_compiled"]["best"],
        "coo_over_csr": out["gimpx_pattern_coo"]["best"] / out["gimpx_pattern_csr"]["best"],
        "matrix_values_coo_over_csr": out["gimpx_matrix_values_coo"]["best"]
        / out["gimpx_matrix_values_csr"]["best"],
    }
    return out


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    warm_up()
    rows = []
    for dim, cells, scheme in (QUICK if args.quick else FULL):
        row = measure(dim, cells, scheme, args.repeats)
        r = row["ratio"]
        print(f"{dim}D {scheme:5s} {row['points']:8d} points: create_matrix "
              f"{row['dolfinx_create_matrix']['best']:.3f} s; gimpx CSR "
              f"{row['gimpx_pattern_csr']['best']:.3f} s ({r['pattern_csr']:.1f}x, "
              f"{r['pattern_csr_per_nonzero']:.2f}x per nonzero), COO "
              f"{row['gimpx_pattern_coo']['best']:.3f} s ({r['pattern_coo']:.1f}x); locate "
              f"compiled {row['gimpx_locate_compiled']['best']:.3f} s, numpy "
              f"{row['gimpx_locate_numpy']['best']:.3f} s "
              f"({r['locate_numpy_over_compiled']:.1f}x); matrix values per iteration CSR "
              f"{row['gimpx_matrix_values_csr']['best']:.3f} s, COO "
              f"{row['gimpx_matrix_values_coo']['best']:.3f} s", flush=True)
        rows.append(row)
    save(args.out, NAME, machine,
         {"cases": QUICK if args.quick else FULL, "repeats": args.repeats,
          "points_per_cell": 2, "measure": "best process CPU time; spread = max / min",
          "command": "python benchmarks/pattern_vs_dolfinx.py " + " ".join(argv or sys.argv[1:])},
         {"rows": rows})
    return {"rows": rows}


if __name__ == "__main__":
    main()
