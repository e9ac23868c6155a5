"""Material update per point: the numpy references against the compiled kernels.

``--material vm`` (the default; results in ``material_update.json``): four cases, each at
1e4, 1e5 and 1e6 points (``--quick``: 1e4 and 1e5): the small-strain von Mises return
(``VonMises.update``, plane strain and 3D) and the whole Hencky finite-strain update with the
von Mises return (``hencky_update``: trial b^e, spectral log, return map, exp, stress, exact
spatial tangent, current gradients and volumes; plane strain with 9 stencil nodes and 3D with
27). The states mix elastic and plastic points (about half of each; softening with a residual
floor, per-point sigma_y0).

``--material dp`` (results in ``material_update_dp.json``): the small-strain Drucker-Prager
return (``DruckerPrager.update``, plane strain and 3D; non-associated, softening to a
residual cohesion, per-point cohesion0) with about a third of the points in each return
region (elastic, cone, apex), recorded as ``region_fractions``.

The compiled path runs on 1 and on 2 numba threads (``--threads 1``: on one); below
``gimpx.materials.kernels.PARALLEL`` points it uses one thread whatever the setting (the
policy users get), which the results record as ``threads_used``.

Times are the best wall time of at least 3 repeats (one for a numpy run over 5 s), with the
process CPU time beside it; per point in microseconds. Each update allocates its outputs
(about 1.8 kB per point in 3D Hencky): with the allocator's defaults those above 32 MiB
arrive as fresh pages, which the system faults and zeroes on their first write, a part of
every repeat; ``--keep-freed-memory`` keeps freed memory in the process, as ``gimpx run``
does, so that each repeat reuses the last one's pages.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    best_wall_cpu,
    keep_freed_memory_or_fail,
    machine_info,
    parser,
    save,
    set_threads,
)

NAME = "material_update"
FULL = (10_000, 100_000, 1_000_000)
QUICK = (10_000, 100_000)
#: the cases of each ``--material`` and the name of its results file
CASES = {"vm": ("small_vm_2d", "small_vm_3d", "hencky_vm_2d", "hencky_vm_3d"),
         "dp": ("small_dp_2d", "small_dp_3d")}
NAMES = {"vm": NAME, "dp": NAME + "_dp"}
MATERIALS = {"vm": "VonMises(1e4, 0.3, 20, H=-400, residual 5)",
             "dp": "DruckerPrager(1e4, 0.3, c=10, phi=30, psi=10, plane_strain fit, H=-400, "
                   "residual cohesion 3)"}


def _material():
    import gimpx

    return gimpx.VonMises(1.0e4, 0.3, 20.0, hardening=-400.0, residual_yield=5.0)


def _drucker_prager():
    import gimpx

    return gimpx.DruckerPrager(1.0e4, 0.3, 10.0, 30.0, 10.0, hardening=-400.0,
                               residual_cohesion=3.0)


def _dp_inputs(n: int, dim: int, rng: np.random.Generator) -> tuple:
    """The Drucker-Prager case: deviatoric and volumetric strains of mixed sizes, about a
    third of the points in each return region."""
    material = _drucker_prager()
    state = material.initial_state(n)
    state["cohesion0"][:] = 10.0 * rng.uniform(0.8, 1.2, n)
    state["eq_plastic_strain"][:] = rng.choice([0.0, 0.005, 0.05], n)
    strain = rng.normal(size=(n, 3, 3)) * rng.choice([1e-4, 2e-3, 2e-2], n)[:, None, None]
    strain = 0.5 * (strain + strain.transpose(0, 2, 1))
    strain[:, [0, 1, 2], [0, 1, 2]] += (rng.normal(size=n)
                                        * rng.choice([1e-4, 1e-2], n))[:, None]
    if dim == 2:
        strain[:, 2, :] = strain[:, :, 2] = 0.0
    return material, (strain, state, dim)


def _inputs(case: str, n: int, seed: int = 0) -> tuple:
    """The arguments of one case: half the points stay elastic, half yield (Drucker-Prager:
    :func:`_dp_inputs`)."""
    rng = np.random.default_rng(seed)
    dim = 2 if case.endswith("2d") else 3
    if case.startswith("small_dp"):
        return _dp_inputs(n, dim, rng)
    material = _material()
    state = material.initial_state(n)
    state["sigma_y0"][:] = 20.0 * rng.uniform(0.8, 1.2, n)
    state["eq_plastic_strain"][:] = rng.choice([0.0, 0.01, 0.1], n)
    scale = np.where(rng.random(n) < 0.5, 2e-4, 2e-2)[:, None, None]
    if case.startswith("small"):
        strain = rng.normal(size=(n, 3, 3)) * scale
        strain = 0.5 * (strain + strain.transpose(0, 2, 1))
        if dim == 2:
            strain[:, 2, :] = strain[:, :, 2] = 0.0
        return material, (strain, state, dim)
    nn = 9 if dim == 2 else 27
    grad = rng.normal(size=(n, dim, dim)) * scale
    G_n = rng.normal(size=(n, nn, dim))
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    return material, (grad, G_n, F_n, F_n.copy(), np.ones(n), state, dim)


def _call(case: str, material, args):
    from gimpx.kinematics.hencky import hencky_update

    if case.startswith("small"):
        return material.update(*args)
    return hencky_update(material, *args)


def measure(case: str, n: int, path: str, threads: int) -> dict:
    """Best wall and CPU time per point (us) of one case, size and path."""
    import numba

    from gimpx.materials import kernels

    numba.set_num_threads(threads)
    material, args = _inputs(case, n)
    material.compiled = path == "compiled"
    first = time.perf_counter()
    result = _call(case, material, args)
    once = time.perf_counter() - first
    repeats = 1 if once > 5.0 else 3
    wall, cpu, result = best_wall_cpu(lambda: _call(case, material, args), repeats=repeats,
                                      min_total=0.5)
    state = args[-2]  # (strain, state, dim) or (..., state, dim)
    plastic = float(np.mean(result.state["eq_plastic_strain"] > state["eq_plastic_strain"]))
    used = 1 if path == "numpy" else (threads if n >= kernels.PARALLEL else 1)
    out = {"wall_us_per_point": 1e6 * wall / n, "cpu_us_per_point": 1e6 * cpu / n,
           "repeats": repeats, "threads_used": used, "plastic_fraction": plastic}
    if case.startswith("small_dp"):
        strain, state, _ = args
        counts = np.bincount(material.regions(strain - state["plastic_strain"], state),
                             minlength=3)
        out["region_fractions"] = dict(zip(("elastic", "cone", "apex"),
                                           (counts / n).tolist(), strict=True))
    return out


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--material", choices=sorted(CASES), default="vm",
                   help="vm: the von Mises cases (material_update.json, the default); dp: the "
                        "Drucker-Prager cases (material_update_dp.json)")
    p.add_argument("--keep-freed-memory", action="store_true",
                   help="serve large arrays from glibc's heap and keep freed memory "
                        "(gimpx.memory.keep_freed_memory, as `gimpx run` does), so that each "
                        "update's outputs reuse the pages of the last one; results in "
                        "NAME_keep_freed.json. Default: the allocator's defaults, where "
                        "outputs of more than 32 MiB arrive as fresh pages")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = p.parse_args(argv)
    set_threads(args.threads)
    import numba

    keep_freed_memory_or_fail(args.keep_freed_memory)

    machine = machine_info()
    sizes = QUICK if args.quick else FULL
    max_threads = min(2, numba.config.NUMBA_NUM_THREADS)
    cases = CASES[args.material]
    # compile (or load the cached kernels) before timing
    for case in cases:
        m, a = _inputs(case, 2000)
        m.compiled = True
        _call(case, m, a)
    results: dict = {}
    for case in cases:
        results[case] = {}
        for n in sizes:
            row = {"numpy": measure(case, n, "numpy", 1)}
            for threads in range(1, max_threads + 1):
                row[f"compiled_{threads}"] = measure(case, n, "compiled", threads)
            base = row["numpy"]["wall_us_per_point"]
            row["speedup"] = {k: base / v["wall_us_per_point"] for k, v in row.items()
                              if k.startswith("compiled")}
            if "compiled_2" in row:
                row["two_threads_over_one"] = (row["compiled_1"]["wall_us_per_point"]
                                               / row["compiled_2"]["wall_us_per_point"])
            results[case][str(n)] = row
            line = ", ".join(f"{k} {v['wall_us_per_point']:.3f}" for k, v in row.items()
                             if isinstance(v, dict) and "wall_us_per_point" in v)
            print(f"{case:13s} n = {n:>8d}: us/point {line}; numpy / compiled_1 "
                  f"{row['speedup']['compiled_1']:.1f}x", flush=True)
    name = NAMES[args.material] + ("_keep_freed" if args.keep_freed_memory else "")
    save(args.out, name, machine,
         {"sizes": list(sizes), "cases": list(cases), "material": MATERIALS[args.material],
          "max_threads": max_threads,
          "allocator": ("freed memory kept (gimpx.memory.keep_freed_memory)"
                        if args.keep_freed_memory else "the C library's defaults"),
          "command": " ".join(["python benchmarks/material_update.py", *argv])}, results)
    return results


if __name__ == "__main__":
    main()
