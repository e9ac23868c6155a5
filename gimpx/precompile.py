"""Compile gimpx's kernels ahead of the first run: ``gimpx precompile``.

The compiled kernels (numba, ``cache=True``) are compiled on their first call and stored in
numba's cache (``__pycache__`` beside the sources, or ``NUMBA_CACHE_DIR``). Without this
step the first run after an install pays for that compilation: on the Hencky self-weight
column of 4096 points (``benchmarks/process_cost.py``) about 34 s of a 36 s process, against
2.5 s once the cache holds the kernels. ``make install`` runs this command once, so that the
first run is a warm one.

It runs a set of small scenes with every kernel pair taking its compiled twin whatever the
size (:func:`gimpx.dispatch.compiled_at_every_size`): 2D and 3D columns with MPM, uGIMP and
cpGIMP at small and finite strain, and the plane-strain compression block with von Mises,
Drucker-Prager and Mohr-Coulomb, local and gradient-regularised, at small and finite strain,
with moving points, empty cells and a platen on the particles; a footing on the particles
with B-bar and F-bar; the 1D softening bar, local and gradient. Between them they call every
compiled kernel of gimpx with the argument types a run passes (checked by
``tests/test_precompile.py``: a run after this step compiles nothing).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from gimpx.dispatch import compiled_at_every_size, numba
from gimpx.errors import ConvergenceError, GimpxError


@dataclass
class Warmup:
    """One small scene run to compile the kernels it calls.

    Attributes:
        name: what it runs.
        seconds: wall time of the run (compilation included, or loading from the cache).
        failed: the reason, when the run stopped early (the kernels it called are compiled
            all the same; the other scenes run regardless).
    """

    name: str
    seconds: float
    failed: str | None = None


def _scenes() -> Iterator[tuple[str, Callable]]:
    """The warm-up scenes: (name, a function returning a gimpx Problem)."""
    from gimpx import problems
    from gimpx.kinematics import FiniteStrain
    from gimpx.materials import DruckerPrager, MohrCoulomb

    def column(dim: int, scheme: str, finite: bool) -> Callable:
        def build():
            problem = problems.column_problem(dim, 4, 2, scheme=scheme, steps=1, headroom=1)
            if finite:
                problem.scene.effects.append(FiniteStrain())
            return problem
        return build

    for dim in (2, 3):
        for scheme in ("mpm", "ugimp", "cpgimp"):
            for finite in (False, True):
                strain = "finite" if finite else "small"
                yield f"column {dim}D {scheme}, {strain} strain", column(dim, scheme, finite)

    materials = {
        "von Mises": lambda: None,
        "Drucker-Prager": lambda: DruckerPrager(1000.0, 0.3, 1.0, 20.0, 5.0, hardening=-50.0),
        "Mohr-Coulomb": lambda: MohrCoulomb(1000.0, 0.3, 1.0, 20.0, 5.0, hardening=-50.0),
    }

    def block(material: Callable, gradient: bool, finite: bool) -> Callable:
        def build():
            return problems.shear_band_block(
                4, gradient, displacements=(0.004, 0.008), empty_cells=1, move_points=True,
                finite_strain=finite, following_platen=True, material=material())
        return build

    for label, material in materials.items():
        for gradient in (False, True):
            for finite in (False, True):
                kind = "gradient" if gradient else "local"
                strain = "finite" if finite else "small"
                yield (f"compression block, {label}, {kind}, {strain} strain",
                       block(material, gradient, finite))

    def footing(finite: bool, patch: str) -> Callable:
        def build():
            return problems.penetrating_footing(2, 2, penetration=0.02, steps=2,
                                                finite_strain=finite, patch=patch)
        return build

    for finite in (False, True):
        for patch in ("group", "cell"):
            label = "F-bar, finite" if finite else "B-bar, small"
            yield f"footing on the particles, {label} strain, {patch} patch", \
                footing(finite, patch)

    def cantilever(patch: str) -> Callable:
        def build():
            from gimpx.kinematics import BBar
            problem = problems.cantilever_scene(1, 2, "cpgimp", steps=1, k_max=0.5)
            problem.scene.effects.append(BBar(patch=patch))
            return problem
        return build

    for patch in ("group", "cell"):
        yield f"cantilever, F-bar on the CSR matrix, {patch} patch", cantilever(patch)

    def bar(gradient: bool) -> Callable:
        def build():
            return problems.softening_bar_problem(10, 4, gradient=gradient, steps=3)
        return build

    for gradient in (False, True):
        yield f"1D softening bar, {'gradient' if gradient else 'local'}", bar(gradient)


def precompile(report: Callable[[Warmup], None] | None = None) -> list[Warmup]:
    """Run the warm-up scenes, so that numba's cache holds every compiled kernel.

    Args:
        report: called with each scene's :class:`Warmup` as it finishes (e.g. to print it).

    Returns:
        One :class:`Warmup` per scene. Without numba: an empty list (nothing to compile).
    """
    if numba is None:  # pragma: no cover - numba is a dependency
        return []
    done: list[Warmup] = []
    logger = logging.getLogger("gimpx")
    level = logger.level
    logger.setLevel(logging.ERROR)  # (the warm-up scenes' own messages are not the user's)
    try:
        with compiled_at_every_size():
            _run(done, report)
    finally:
        logger.setLevel(level)
    return done


def _run(done: list[Warmup], report: Callable[[Warmup], None] | None) -> None:
    """The loop of :func:`precompile` (appends to ``done``)."""
    from gimpx.solver import Solver

    for name, build in _scenes():
        t0 = time.perf_counter()
        failed = None
        solver = None
        try:
            scene = build().scene
            solver = Solver(scene)
            for k, factor in enumerate(scene.loading.factors(), start=1):
                solver.advance(float(factor), k)
        except (ConvergenceError, GimpxError) as exc:  # the kernels it called are compiled
            failed = " ".join(str(exc).split())
        except Exception as exc:  # noqa: BLE001 - a warm-up scene must not stop the others
            failed = f"{type(exc).__name__}: " + " ".join(str(exc).split())
        finally:
            if solver is not None:
                solver.close()
        done.append(Warmup(name, time.perf_counter() - t0, failed))
        if report is not None:
            report(done[-1])
    t0 = time.perf_counter()
    _public_kernels()
    done.append(Warmup("public kernels no solver step calls", time.perf_counter() - t0))
    if report is not None:
        report(done[-1])


def _public_kernels() -> None:
    """Call the compiled kernels that gimpx's solver does not call but a user's code may
    (:func:`gimpx.assembly.particle_force`) on small C-ordered float64 arrays."""
    import numpy as np

    from gimpx.assembly import particle_force

    particle_force(np.zeros((4, 4, 2)), np.zeros((4, 3, 3)), np.ones(4), compiled=True)
