"""One against two numba threads on the hot kernels of a Newton iteration: the stiffness values
onto the node pairs (``pair_stiffness``) and the fused internal force (``force_vector``), uGIMP
2D, from 1e3 to 1e6 points (2 points per cell and axis). Best wall time of the repeats per
thread count, the counts alternating call by call in one process (``numba.set_num_threads``);
gimpx runs these kernels on one thread below ``gimpx.dispatch.PARALLEL`` points whatever the
setting, so at small sizes the two columns time the same serial code (the check that two
threads never slow small problems).

The same run times the STREAM triad a = b + s c (numba, ``prange``) on 1 and 2 threads, in
cache (3 x 5e5 doubles, 12 MB, within the 32 MB L3) and from memory (3 x 2e7 doubles,
480 MB): what a second core can add to a kernel bound by compute, and to one bound by the
memory's bandwidth."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import block_scene, machine_info, parser, save  # noqa: E402

NAME = "kernel_threads"
FULL = (16, 50, 158, 250, 500)
QUICK = (16, 50)


def alternated(kernel, repeats: int) -> dict[int, list[float]]:
    """Wall times of ``kernel()`` on 1 and 2 numba threads, the counts alternating call by
    call (1, 2, 1, 2, ...) after one untimed call each, so that a slow spell of the shared
    machine falls on both.

    Returns:
        {threads: [seconds of each repeat]}.
    """
    import numba

    times: dict[int, list[float]] = {1: [], 2: []}
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        kernel()
    for _ in range(repeats):
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            t0 = time.perf_counter()
            kernel()
            times[threads].append(time.perf_counter() - t0)
    return times


def triad_rows(repeats: int) -> list[dict]:
    """The STREAM triad a = b + 3 c on 1 and 2 threads: best time and GB/s (24 bytes per
    entry: two reads and one write)."""
    import numba

    @numba.njit(parallel=True, cache=False)
    def triad(a, b, c):  # pragma: no cover - compiled
        for i in numba.prange(a.size):
            a[i] = b[i] + 3.0 * c[i]

    rows = []
    for n, where in ((500_000, "cache"), (20_000_000, "memory")):
        a, b, c = np.zeros(n), np.ones(n), np.ones(n)
        row = {"entries": n, "from": where}
        inner = max(1, 20_000_000 // n)  # repeat small arrays to a measurable time

        def run(a=a, b=b, c=c, inner=inner):
            for _ in range(inner):
                triad(a, b, c)

        times = alternated(run, repeats)
        for threads in (1, 2):
            row[f"seconds_{threads}"] = min(times[threads]) / inner
            row[f"gb_per_s_{threads}"] = 24.0 * n / row[f"seconds_{threads}"] / 1e9
        row["speedup"] = row["seconds_1"] / row["seconds_2"]
        rows.append(row)
        print(f"triad, {n:9d} entries ({where}): {row['gb_per_s_1']:.1f} / "
              f"{row['gb_per_s_2']:.1f} GB/s on 1 / 2 threads ({row['speedup']:.2f}x)",
              flush=True)
    return rows


def main(argv: list[str] | None = None) -> dict:
    import gimpx
    from gimpx.assembly import StencilAssembler

    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    machine = machine_info()
    rows = []
    for cells in (QUICK if args.quick else FULL):
        scene = block_scene(2, cells)
        st = gimpx.build_stencil(scene.grid, scene.points, "ugimp")
        asm = StencilAssembler(scene.grid, st)
        i = np.eye(2)
        tangent = (0.6 * np.einsum("ij,kl->ijkl", i, i) + 0.4 * np.einsum("ik,jl->ijkl", i, i)
                   + 0.4 * np.einsum("il,jk->ijkl", i, i))[None]
        stress = np.ones((scene.points.count, 3, 3))
        v = scene.points.volume
        row = {"points": scene.points.count}
        kernels = {
            "pair_stiffness": lambda a=asm, g=st.gradients, t=tangent, w=v:
                a.group_stiffness(g, t, w),
            "force_vector": lambda a=asm, g=st.gradients, s=stress, w=v:
                a.internal_force(g, s, w)}
        for name, kernel in kernels.items():
            times = alternated(kernel, args.repeats)
            for threads in (1, 2):
                row[f"{name}_{threads}"] = min(times[threads])
                row[f"{name}_{threads}_all"] = times[threads]
        row["speedup_pair_stiffness"] = row["pair_stiffness_1"] / row["pair_stiffness_2"]
        row["speedup_force_vector"] = row["force_vector_1"] / row["force_vector_2"]
        asm.destroy()
        rows.append(row)
        print(f"{row['points']:8d} points: pair_stiffness 1/2 threads "
              f"{row['pair_stiffness_1']:.4f} / {row['pair_stiffness_2']:.4f} s "
              f"({row['speedup_pair_stiffness']:.2f}x), force_vector "
              f"{row['force_vector_1']:.4f} / {row['force_vector_2']:.4f} s "
              f"({row['speedup_force_vector']:.2f}x)", flush=True)
    triad = triad_rows(args.repeats)
    save(args.out, NAME, machine,
         {"cells": QUICK if args.quick else FULL, "repeats": args.repeats, "scheme": "ugimp",
          "command": "python benchmarks/kernel_threads.py " + " ".join(argv or sys.argv[1:])},
         {"rows": rows, "triad": triad})
    return {"rows": rows, "triad": triad}


if __name__ == "__main__":
    main()
