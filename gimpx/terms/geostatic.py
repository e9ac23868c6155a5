"""The in-situ (geostatic) stress, set before the loading as a step of its own (step 0).

With ``K0`` (the K0 procedure) every point gets, at zero displacement,

    sigma_v = g sum_{q above p} rho_q t_q + g rho_p t_p / 2,   sigma_h = K0 sigma_v

(compression negative: sigma_yy = -sigma_v, sigma_xx = sigma_zz = -K0 sigma_v in 2D, the
last axis vertical), the weight of the column of points above it up to the surface of the
ground (t_q = 2 l_q the vertical extent of a point's domain; in one layer of density rho
sigma_v = rho g (surface - y)). Without ``K0`` the stress is that of an elastic gravity step:
the scene's gravity applied in one step to the points with each material's elastic part
(E, nu), under the scene's supports (prescribed displacements held at zero), at small strain;
its displacement is then discarded.

Either way the points keep their positions; their strain becomes the elastic strain of that
stress, eps_0 = ((1 + nu) sigma_0 - nu tr(sigma_0) 1) / E (and b^e = exp(2 eps_0) at finite
strain), so that every material reproduces sigma_0 at zero increment, and the scene's
gravity then acts in full in every load step (a dead load, :class:`gimpx.Gravity` with
``dead = True``): the first load step starts in equilibrium. The step is reported as step 0
(its own output files and the ``initial_step`` entry of ``summary.json``).
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import logging

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError, as_float
from gimpx.materials.dispatch import MaterialSet, by_material, members
from gimpx.materials.linear_elastic import LinearElastic
from gimpx.terms.base import Term
from gimpx.terms.dirichlet import Dirichlet
from gimpx.terms.loads import Gravity

LOG = logging.getLogger("gimpx")
Array = npt.NDArray[np.float64]


class Geostatic(Term):
    """Set the in-situ stress before the loading (see the module docstring).

    Args:
        K0: the coefficient of earth pressure at rest, sigma_h / sigma_v (>= 0); None: an
            elastic gravity step gives the stress.
    """

    name = "geostatic"

    def __init__(self, K0: float | None = None) -> None:
        self.K0 = None if K0 is None else as_float(K0, "geostatic K0")

    def check(self, scene) -> None:
        """Refuse a bad K0, a scene without gravity, a second geostatic effect, or (with K0)
        gravity that is not vertical; make the scene's gravity a dead load for the run (the
        prepared run's own copies: the scene is unchanged).

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        if self.K0 is not None and not self.K0 >= 0.0:
            raise GimpxError(f"geostatic K0 must be >= 0 (got {self.K0}).")
        if sum(isinstance(e, Geostatic) for e in scene.effects) > 1:
            raise GimpxError("the scene lists 'geostatic' twice: keep one.")
        found = [i for i, e in enumerate(scene.effects) if isinstance(e, Gravity)]
        if not found:
            raise GimpxError("geostatic sets the stress of the scene's gravity, and the scene "
                             "has none: add [[effects]] type = \"gravity\".")
        if scene.grid.dim < 2:
            raise GimpxError("geostatic needs a 2D or 3D grid (the last axis vertical).")
        g = self.gravity(scene)
        if self.K0 is not None and (np.any(g[:-1] != 0.0) or not g[-1] < 0.0):
            raise GimpxError(f"geostatic with K0 needs gravity along -x[{scene.grid.dim - 1}] "
                             f"(vertical, downwards; got g = {g.tolist()}); omit K0 for an "
                             "elastic gravity step.")
        for i in found:
            if not scene.effects[i].dead:
                dead = copy.copy(scene.effects[i])
                dead.dead = True
                scene.effects[i] = dead

    @staticmethod
    def gravity(scene) -> Array:
        """The sum of the scene's gravity vectors.

        Args:
            scene: the scene or prepared scene.

        Returns:
            g (d,).
        """
        return np.sum([e.g for e in scene.effects if isinstance(e, Gravity)], axis=0)

    def before_loading(self, solver) -> dict:
        """Set the points' stress and strain (and b^e) to the in-situ state.

        Args:
            solver: the :class:`gimpx.Solver` before its first load step.

        Returns:
            What step 0 reports: ``iterations``, ``residuals``, ``active_nodes``,
            ``reactions`` and ``linear_iterations`` of the elastic gravity step (none with
            K0).
        """
        run, points = solver.scene, solver.points
        if self.K0 is None:
            stress, report = self._elastic_step(solver)
        else:
            stress = self.k0_stress(run.grid, points, self.K0, -self.gravity(run)[-1])
            report = {}
        strain = by_material(run.material, points.material, elastic_strain, stress)
        points.stress, points.strain = stress, strain
        if run.finite_strain:
            lam, q = np.linalg.eigh(strain)
            points.be = (q * np.exp(2.0 * lam)[:, None, :]) @ q.transpose(0, 2, 1)
        _warn_outside_yield(run.material, points)
        return report

    @staticmethod
    def k0_stress(grid, points, K0: float, g: float) -> Array:
        """The K0 stress of the module docstring (N, 3, 3), collective under MPI.

        Args:
            grid: the background grid (its comm and spacing).
            points: this rank's points.
            K0: sigma_h / sigma_v.
            g: the magnitude of gravity (along -x[d-1]).

        Returns:
            Cauchy stress (N, 3, 3), compression negative.
        """
        d = points.dim
        comm = grid.comm
        # the weight per unit area of each point's domain, rho t = m / v * 2 l
        weight = points.mass / points.volume * 2.0 * points.half_width[:, d - 1]
        key = np.rint(points.x[:, : d - 1] / (1e-6 * grid.spacing[: d - 1])).astype(np.int64)
        mine = (key, points.x[:, d - 1], weight)
        parts = comm.allgather(mine) if comm.size > 1 else [mine]
        start = sum(p[1].size for p in parts[: comm.rank])
        keys, y, w = (np.concatenate([p[k] for p in parts]) for k in range(3))
        _, column = np.unique(keys, axis=0, return_inverse=True)
        column = column.ravel()
        order = np.lexsort((-y, column))  # by column, the top first
        csum = np.cumsum(w[order])
        starts = np.r_[0, np.flatnonzero(np.diff(column[order])) + 1]
        before = np.repeat(csum[starts] - w[order][starts], np.diff(np.r_[starts, y.size]))
        above = np.empty(y.size)
        above[order] = csum - before - 0.5 * w[order]  # the points above, half its own
        sigma_v = g * above[start: start + points.count]
        stress = np.zeros((points.count, 3, 3))
        for a in range(3):
            stress[:, a, a] = -K0 * sigma_v
        stress[:, d - 1, d - 1] = -sigma_v
        return stress

    def _elastic_step(self, solver) -> tuple[Array, dict]:
        """One linear step of the scene's gravity on the elastic parts of the materials."""
        run = solver.scene
        elastic = [LinearElastic(*_elastic_constants(m)) for m in members(run.material)]
        material = elastic[0] if len(elastic) == 1 else MaterialSet(
            dict(zip(run.material.names, elastic, strict=True)))
        points = solver.points.copy()
        eye = np.broadcast_to(np.eye(3), (points.count, 3, 3))
        points.stress, points.strain = np.zeros_like(points.stress), np.zeros_like(points.strain)
        points.F, points.be, points.state = eye.copy(), eye.copy(), {}
        effects = []
        for e in run.effects:
            if isinstance(e, Gravity):
                effects.append(Gravity(e.g))
            elif isinstance(e, Dirichlet) and e.kind == "displacement":
                effects.append(Dirichlet(e.axis, e.position, "fixed", e.components,
                                         within=e.within, name=e.label))
            elif isinstance(e, Dirichlet) or not (
                    e.applies_loads or isinstance(e, Geostatic) or e.kinematics() is not None
                    or e.point_law(material) is not None or e.field(run.grid) is not None):
                effects.append(e)
        source = run.source
        scene = dataclasses.replace(
            source, points=points, material=material, effects=effects,
            loading=type(run.loading)(steps=1), kinematics="small", move_points=False,
            output=type(run.output)(), name=f"{run.name}_geostatic")
        step = type(solver)(scene)
        try:
            step.run()
        finally:
            step.close()
        done = step.history[0]
        report = {k: getattr(done, k) for k in ("iterations", "residuals", "active_nodes",
                                                "reactions", "linear_iterations")}
        return step.points.stress, report


def _elastic_constants(material) -> tuple[float, float]:
    E, nu = getattr(material, "E", None), getattr(material, "nu", None)
    if E is None or nu is None:
        raise GimpxError(f"geostatic needs the elastic constants E and nu of every material; "
                         f"{type(material).__name__} has none.")
    return float(E), float(nu)


def elastic_strain(material, stress: Array) -> Array:
    """eps = ((1 + nu) sigma - nu tr(sigma) 1) / E, (N, 3, 3), with the material's E, nu.

    Args:
        material: a material with E and nu.
        stress: (N, 3, 3).

    Returns:
        The elastic strain (N, 3, 3).
    """
    E, nu = _elastic_constants(material)
    trace = np.trace(stress, axis1=1, axis2=2)
    return ((1.0 + nu) * stress - nu * trace[:, None, None] * np.eye(3)) / E


def _warn_outside_yield(material, points) -> None:
    """Log a warning when the in-situ stress lies outside a material's yield surface (the
    first load step then returns those points to it and does not start in equilibrium)."""
    def outside(m, stress, state):
        f = getattr(m, "yield_function", None)
        if f is None:
            return np.zeros(stress.shape[0], dtype=bool)
        scale = max(float(np.abs(stress).max(initial=0.0)), 1e-300)
        takes_dim = len(inspect.signature(f).parameters) >= 3  # von Mises asks for it
        values = f(stress, state, 3) if takes_dim else f(stress, state)
        return np.asarray(values) > 1e-9 * scale

    bad = by_material(material, points.material, outside, points.stress, points.state)
    if np.any(bad):
        LOG.warning("the in-situ stress lies outside the yield surface at %d point(s): the "
                    "first load step returns them to it (it does not start in equilibrium); "
                    "choose K0 within the strength of the material", int(np.sum(bad)))
