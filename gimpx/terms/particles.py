"""Conditions carried by particles: they follow the material wherever it moves.

A condition on a grid plane stays on the grid while the material moves away from it (a
platen or footing then drives the body for about a cell at most). The terms here act on a
set of particles instead, through the particles' stencils, which every load step rebuilds
at the particles' current positions:

* :class:`ParticleDisplacement`: a prescribed displacement of the chosen particles, imposed
  by a penalty (a rigid platen or footing made of the body's own surface particles);
* :class:`ParticleTraction`: a force per reference area on the chosen (surface) particles,
  a dead load that moves with them.

The penalty. With u_p = x_p - X_p the displacement of particle p, g_p(lambda) = lambda g_p
its prescribed value and P the projection on the prescribed components, the penalty energy
is

    Pi = 1/2 sum_p k_p norm(P (u_p - g_p))^2,     k_p = beta E V0_p / h^2,

with V0_p the particle's reference volume, h the smallest grid spacing, E the material's
Young's modulus (or the given ``stiffness``) and beta the dimensionless penalty (default
:data:`DEFAULT_PENALTY`). In a load step u_p = u_p^n + sum_v S_vp du_v with the weights of
the step (fixed within the step), so the nodal force and its tangent are exactly

    r_v = sum_p S_vp k_p P (u_p^n + sum_w S_wp du_w - g_p),
    K_vw = sum_p k_p S_vp S_wp P,

a stiffness constant within the step (a constant block, :meth:`Term.constant_blocks`).
The penalty's reaction (the force the condition exerts on the body) is its own force,
R = sum_p k_p P (g_p - u_p), reported under the condition's name.

The error of the penalty. The particles miss their prescribed displacement by
norm(P (u_p - g_p)) = norm(f_p) / k_p, where f_p is the force the particle carries: for a particle
of a loaded surface with traction t and facet area A_p = V0_p / l_p (l_p its domain length
normal to the surface), norm(u_p - g_p) / h = (norm(t) / (beta E)) (h / l_p). The relative errors
of displacements and forces are therefore O(1 / beta), of the order of the elastic strain
norm(t) / E over beta (measured: ``python demos/following_platen.py``, docs/results/
following_platen.json, the error against beta). beta = 1e3 keeps them near 1e-3 of an
elastic strain, far below the discretisation error, and adds three orders of magnitude to
the condition number of the stiffness, which the direct solver does not notice.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI
from gimpx.errors import GimpxError, as_float, as_int, as_vector
from gimpx.points import MaterialPoints
from gimpx.terms.base import Iterate, Residual, StepData, Term
from gimpx.terms.loads import Load, map_point_forces

Array = npt.NDArray[np.float64]

#: the default dimensionless penalty beta of :class:`ParticleDisplacement`
DEFAULT_PENALTY = 1e3
#: the point state that carries the displacement of the loaded face of a face condition
#: (:class:`ParticleDisplacement` with ``face``), one (N, d) array per condition: the sum of
#: the converged steps' face increments, sum over the steps of N_v(x_face) du_v
FACE_DISPLACEMENT = "face_displacement"
#: the faces of the particles' domains a condition may act on
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


def _box(box, where: str) -> tuple[Array, Array] | None:
    if box is None:
        return None
    if not isinstance(box, list | tuple) or len(box) != 2:
        raise GimpxError(f"{where} 'box' must be (lower, upper) corners (got {box!r}).")
    return tuple(as_vector(b, f"{where} box") for b in box)  # type: ignore[return-value]


def _ids(ids, where: str) -> npt.NDArray[np.int64] | None:
    if ids is None:
        return None
    return np.array([as_int(i, f"{where} ids", 0) for i in np.atleast_1d(
        np.asarray(ids, dtype=object))], dtype=np.int64)


class _ParticleSet:
    """The particles a condition acts on: those whose reference position X lies in ``box``
    (lower, upper), or those with the given ``ids``; resolved once, at validation, into the
    global ids of the chosen particles (which then travel with the points)."""

    def __init__(self, where: str, box, ids) -> None:
        self.where = where
        self.box = _box(box, where)
        self.ids = _ids(ids, where)
        self.chosen = np.zeros(0, np.int64)

    def resolve(self, scene) -> None:
        """Find the chosen particles (collective).

        Args:
            scene: the prepared scene (its grid and this rank's points).

        Raises:
            GimpxError: neither or both of box and ids, a box of the wrong dimension, ids
                that do not exist, or no particle chosen.
        """
        dim, comm = scene.grid.dim, scene.grid.comm
        if (self.box is None) == (self.ids is None):
            raise GimpxError(f"{self.where} needs exactly one of 'box' (the particles whose "
                             "reference position lies in it) or 'ids'.")
        points = scene.points
        if self.ids is not None:
            known = np.isin(self.ids, scene.global_ids)
            if not np.all(known):
                raise GimpxError(f"{self.where} ids {self.ids[~known][:5].tolist()} do not "
                                 "exist.")
            self.chosen = np.unique(self.ids)
            return
        lower, upper = self.box
        if lower.size != dim or upper.size != dim:
            raise GimpxError(f"{self.where} 'box' needs (lower, upper) with {dim} coordinates "
                             "each.")
        if np.any(upper < lower):
            raise GimpxError(f"{self.where} box upper {upper.tolist()} must not be below its "
                             f"lower {lower.tolist()}.")
        tol = 1e-9 * np.asarray(scene.grid.spacing, dtype=float)
        inside = np.all((points.x0 >= lower - tol) & (points.x0 <= upper + tol), axis=1)
        mine = points.ids[inside]
        chosen = np.concatenate(comm.allgather(mine)) if comm.size > 1 else mine
        if chosen.size == 0:
            raise GimpxError(f"{self.where}: no particle lies in the box from "
                             f"{lower.tolist()} to {upper.tolist()} (reference positions): "
                             "enlarge the box or give 'ids'.")
        self.chosen = np.unique(chosen)

    def local(self, points) -> npt.NDArray[np.int64]:
        """Indices of the chosen particles among this rank's points (n_sel,)."""
        return np.flatnonzero(np.isin(points.ids, self.chosen))


class ParticleDisplacement(Term):
    """A prescribed displacement of a set of particles, imposed by a penalty through their
    stencils (see the module docstring for the equations and the error).

    The chosen particles' ``components`` of displacement (from their reference positions)
    take ``value`` times the load factor: a number, one number per component, or a function
    of the reference positions X (n, d) -> (n,) or (n, n_components). The condition follows
    the particles through any deformation: a rigid smooth platen is the top particles with
    ``components = [1]``; a rough one prescribes both components.

    Args:
        components: the prescribed displacement components (0 .. d-1).
        value: the displacement at load factor 1 (number, sequence, or function of X).
        box: (lower, upper) corners: the particles whose reference position lies in it.
        ids: the ids of the particles (instead of ``box``).
        penalty: the dimensionless penalty beta (default :data:`DEFAULT_PENALTY`).
        stiffness: the modulus that scales the penalty (default: the material's E).
        name: the label of the condition's reaction (default ``particle_displacement``).
        face: None (default) to impose the displacement at the particles' centres, through
            their GIMP weights S_vp; or the face of their domains on the loaded surface
            ("+y": the top face, "-x", ...), to impose it at the centre of that face,
            x_p + l_p e (l_p the current half-width), through the grid's Q1 functions
            N_v(x_p + l_p e). At the centres the penalty's force enters half a point
            spacing inside the body, which costs a boundary layer whose error in the
            force is O(h) (measured: 5.4 %, 2.5 %, 1.2 % of the elastic plane-strain
            force for h = 1/4, 1/8, 1/16 of the height); on the face, with cpGIMP domains,
            the force enters at the surface as a traction's does. The face's
            displacement is the sum of the converged steps' increments at the face,
            kept in the point state (:data:`FACE_DISPLACEMENT`), so that a step starts
            from the gap the last one converged to; recomputing it from the moved centre
            and the domain's new half-width would differ from it by what the Q1 field at
            the face and the GIMP weights at the centre do not share, which the penalty
            turns into an out-of-balance force (35 times the force scale after the
            elastic step of the softening block of ``demos/compression_band.py``, over a
            hundred times after the next steps).

    Raises:
        GimpxError: bad arguments (at validation: a component that does not exist, a scene
            under indirect control, no modulus to scale the penalty, no particle chosen).
    """

    name = "particle_displacement"

    def __init__(
        self,
        components: Sequence[int] | int,
        value: float | Sequence[float] | Callable = 0.0,
        box: tuple[Sequence[float], Sequence[float]] | None = None,
        ids: Sequence[int] | None = None,
        penalty: float = DEFAULT_PENALTY,
        stiffness: float | None = None,
        name: str | None = None,
        face: str | None = None,
    ) -> None:
        where = "particle_displacement"
        if name is not None and (not isinstance(name, str) or not name):
            raise GimpxError(f"{where} name must be a non-empty string (got {name!r}).")
        self.label = name
        comps = [components] if isinstance(components, int | float) else list(components)
        if not comps:
            raise GimpxError(f"{where} needs at least one component.")
        self.components = [as_int(c, f"{where} component", 0) for c in comps]
        if len(set(self.components)) != len(self.components):
            raise GimpxError(f"{where} components {self.components} repeat one.")
        self.value = value
        if not callable(value):
            v = np.atleast_1d(np.asarray(value, dtype=float))
            if v.size not in (1, len(self.components)) or not np.all(np.isfinite(v)):
                raise GimpxError(f"{where} value must be a finite number or one per "
                                 f"component ({len(self.components)}); got {value!r}.")
        self.penalty = as_float(penalty, f"{where} penalty")
        if self.penalty <= 0.0:
            raise GimpxError(f"{where} penalty must be > 0 (got {self.penalty}).")
        self.stiffness = None if stiffness is None else as_float(stiffness, f"{where} stiffness")
        if self.stiffness is not None and self.stiffness <= 0.0:
            raise GimpxError(f"{where} stiffness must be > 0 (got {self.stiffness}).")
        if face is not None and face not in FACES:
            raise GimpxError(f"{where} face '{face}' unknown; use one of {FACES} (or none: "
                             "the particles' centres).")
        self.face = face
        self.particles = _ParticleSet(where, box, ids)
        self._modulus = 0.0
        self._h = 1.0
        self._step: dict = {}

    # -- declarations -------------------------------------------------------------------------
    def check(self, scene) -> None:
        """Refuse a component outside the dimension, indirect control, a missing modulus and
        an empty set of particles; resolve the particles (collective).

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        dim = scene.grid.dim
        if self.face is not None and "xyz".index(self.face[1]) >= dim:
            raise GimpxError(f"particle_displacement face '{self.face}' does not exist in "
                             f"{dim}D.")
        for c in self.components:
            if not 0 <= c < dim:
                raise GimpxError(f"particle_displacement component {c} does not exist in "
                                 f"{dim}D (0..{dim - 1}).")
        if scene.loading.control is not None:
            raise GimpxError("particle_displacement prescribes the displacement by the load "
                             "factor; it is not combined with indirect control (remove "
                             "[loading] control).")
        modulus = self.stiffness
        if modulus is None:
            modulus = getattr(scene.material, "E", None)
            if modulus is None:
                raise GimpxError("particle_displacement scales its penalty with the "
                                 "material's E: this material has none; give 'stiffness'.")
        self._modulus = float(modulus)
        self._h = float(np.min(scene.grid.spacing))
        self.particles.resolve(scene)
        self._prescribed(scene.points, self.particles.local(scene.points))

    def supported_dofs(self, grid, points, stencil) -> npt.NDArray[np.int64] | None:
        """The dofs of the prescribed components at the nodes the chosen particles reach (the
        penalty holds them, so the check for rigid-body modes counts them).

        Args:
            grid: the background grid.
            points: this rank's points.
            stencil: their stencil.

        Returns:
            Local dof indices (node * d + component).
        """
        sel = self.particles.local(points)
        nodes = np.unique(stencil.nodes[sel][stencil.weights[sel] > 0.0])
        comps = np.asarray(self.components, dtype=np.int64)
        return (nodes[:, None] * grid.dim + comps[None, :]).ravel()

    # -- the penalty --------------------------------------------------------------------------
    def _prescribed(self, points, sel) -> Array:
        """The prescribed displacement at load factor 1 of the chosen points (n_sel, n_c)."""
        n, nc = sel.size, len(self.components)
        if callable(self.value):
            X = points.x0[sel].copy()
            if self.face is not None:
                sign, axis = self._face()
                X[:, axis] += sign * points.half_width0[sel, axis]
            value = np.asarray(self.value(X), dtype=float)
            if value.ndim == 1:
                value = np.repeat(value[:, None], nc, axis=1)
            if value.shape != (n, nc) or not np.all(np.isfinite(value)):
                raise GimpxError(f"particle_displacement value function must return finite "
                                 f"values of shape (n,) or (n, {nc}) for n = {n} particles; "
                                 f"got {value.shape}.")
            return value
        return np.broadcast_to(np.atleast_1d(np.asarray(self.value, float)), (n, nc)).copy()

    def stiffnesses(self, points, sel) -> Array:
        """The penalty k_p = beta E V0_p / h^2 of the chosen points (n_sel,).

        Args:
            points: this rank's points.
            sel: indices of the chosen points among them.

        Returns:
            (n_sel,) spring stiffnesses (force per length).
        """
        return self.penalty * self._modulus * points.volume0[sel] / self._h ** 2

    def _face(self) -> tuple[float, int]:
        return (1.0 if self.face[0] == "+" else -1.0), "xyz".index(self.face[1])

    def _face_key(self) -> str:
        """The point state of this condition's face displacement."""
        return f"{FACE_DISPLACEMENT}_{self.reaction_label()}"

    def begin_step(self, step: StepData) -> None:
        """The chosen points of the step, their penalties, prescribed values and
        displacements at the start of the step, and the weights the condition acts through
        (the points' S_vp, or the Q1 functions at their faces; collective).

        Args:
            step: the step's data.
        """
        points, dim, grid = step.points, step.grid.dim, step.grid
        sel = self.particles.local(points)
        comps = np.asarray(self.components)
        projection = np.zeros((dim, dim))
        projection[comps, comps] = 1.0
        u_n = (points.x - points.x0)[sel]
        nodes, weights = step.stencil.nodes[sel], step.stencil.weights[sel]
        if self.face is not None:
            key = self._face_key()
            if key not in points.state:  # the first step: the faces where the domains put them
                sign, axis = self._face()
                start = points.x - points.x0
                start[:, axis] += sign * (points.half_width[:, axis]
                                          - points.half_width0[:, axis])
                points.state[key] = start
            u_n = points.state[key][sel].copy()
            nodes, weights = face_weights(grid, points, sel, self.face)
        self._step = {
            "sel": sel,
            "k": self.stiffnesses(points, sel),
            "g": self._prescribed(points, sel),
            "u_n": u_n,  # every component (a face condition adds to it at the commit)
            "P": projection,
            "nodes": nodes,
            "weights": weights,
        }

    def constant_blocks(self, step: StepData) -> tuple[npt.NDArray, Array] | None:
        """K = sum_p k_p S_p S_p^T (x) P: one block per chosen point on its stencil nodes.

        Args:
            step: the step's data.

        Returns:
            (node blocks (M, nn), matrices (M, nn d, nn d)), or None when this rank has no
            chosen point.
        """
        s = self._step
        sel = s["sel"]
        if sel.size == 0:
            return None
        w = s["weights"]
        blocks = np.einsum("p,pa,pb,ij->paibj", s["k"], w, w, s["P"])
        nn, d = w.shape[1], step.grid.dim
        return s["nodes"], blocks.reshape(sel.size, nn * d, nn * d)

    def _gap_force(self, step: StepData, du: Array | None) -> Array:
        """k_p P (u_p - g_p(lambda)) at the chosen points (n_sel, d): with du None only the
        part constant in the step (u_p = u_p^n)."""
        s = self._step
        sel, comps = s["sel"], self.components
        u = s["u_n"][:, comps]  # (a copy: fancy indexing)
        if du is not None and sel.size:
            u += np.einsum("pa,pak->pk", s["weights"], du[s["nodes"]])[:, comps]
        gap = u - step.load_factor * s["g"]
        out = np.zeros((sel.size, step.grid.dim))
        out[:, comps] = s["k"][:, None] * gap
        return out

    def residual(self, step: StepData, it: Iterate, r: Residual) -> None:
        """The part of the penalty force constant in the step, sum_p S_vp k_p P (u_p^n -
        g_p); the constant block adds K du (collective: ghosts are summed).

        Args:
            step: the step's data (``load_factor``: lambda of g_p(lambda)).
            it: the iterate (unused: the rest is the constant block's).
            r: the residual.
        """
        s = self._step
        forces = self._gap_force(step, None)
        n_nodes, dim = step.stencil.node_volume.size, step.grid.dim
        nodal = np.zeros((n_nodes, dim))
        for i in range(dim):
            nodal[:, i] = np.bincount(s["nodes"].ravel(), minlength=n_nodes,
                                      weights=(s["weights"] * forces[:, i, None]).ravel())
        r.add(step.assembler.nodal_sum(nodal), self.reaction_label())

    def reaction(self, step: StepData, it: Iterate) -> Array:
        """The force the penalty exerts on the body, sum_p k_p P (g_p - u_p), on this rank's
        points (d,); the caller sums over the ranks.

        Args:
            step: the step's data.
            it: the converged iterate.

        Returns:
            (d,) the force (zero on the free components).
        """
        return -self._gap_force(step, it.du).sum(axis=0)

    def gap(self, step: StepData, it: Iterate) -> float:
        """The largest norm(P (u_p - g_p)) of the chosen points on this rank (the penalty's
        error in displacement).

        Args:
            step: the step's data.
            it: the iterate.

        Returns:
            The largest gap (0 with no chosen point here).
        """
        s = self._step
        if s["sel"].size == 0:
            return 0.0
        f = self._gap_force(step, it.du)[:, self.components]
        return float(np.max(np.abs(f) / s["k"][:, None]))

    def commit(self, step: StepData, it: Iterate) -> None:
        """Keep the largest gap of the converged step in ``last_gap`` (over the ranks) and,
        for a face condition, add the step's face increments sum_v N_v(x_face) du_v to the
        chosen points' face displacements (:data:`FACE_DISPLACEMENT`).

        Args:
            step: the step's data.
            it: the converged iterate.
        """
        s = self._step
        if self.face is not None and s["sel"].size:
            increment = np.einsum("pa,pak->pk", s["weights"], it.du[s["nodes"]])
            step.points.state[self._face_key()][s["sel"]] = s["u_n"] + increment
        gap = self.gap(step, it)
        comm = step.grid.comm
        self.last_gap = comm.allreduce(gap, op=MPI.MAX) if comm.size > 1 else gap

    def reaction_label(self) -> str:
        """The given name, else ``particle_displacement``."""
        return self.label or self.name


def face_weights(grid, points, sel, face: str):
    """The grid's Q1 functions at the centres of the chosen points' faces x_p + l_p e
    (collective: a stencil is built on every rank).

    Args:
        grid: the background grid.
        points: this rank's points.
        sel: indices of the chosen points (n_sel,).
        face: "+y", "-x", ...

    Returns:
        Local nodes (n_sel, 2^d) and weights N_v(x_p + l_p e) (n_sel, 2^d).
    """
    from gimpx.stencil import build_stencil

    dim = grid.dim
    sign, axis = (1.0 if face[0] == "+" else -1.0), "xyz".index(face[1])
    xs = points.x[sel].copy()
    xs[:, axis] += sign * points.half_width[sel, axis]
    xs = np.clip(xs, grid.lower, grid.upper)
    at = MaterialPoints(x=xs.reshape(-1, dim), half_width=1e-6 * grid.spacing, volume=1.0,
                        mass=0.0)
    surface = build_stencil(grid, at, "mpm")
    return surface.nodes, surface.weights


class ParticleTraction(Load):
    """A force per reference area on a set of (surface) particles, moving with them.

    Each chosen particle p carries the force t A0_p with A0_p = V0_p / (2 l0_p[axis]) its
    facet area normal to ``axis`` in the reference configuration (V0_p its volume, l0_p its
    domain half-widths), so the total force on a surface of area A is t A: a nominal (first
    Piola-Kirchhoff) traction, scaled by the load factor. The force is mapped to the nodes
    by the particles' current weights, f_v = sum_p S_vp t A0_p, so it follows the particles
    wherever they move; it is a dead load (it does not depend on the step's displacement,
    so its tangent is zero and Newton keeps its quadratic convergence). With ``face`` the
    force acts at the centre of the points' face on the loaded surface, through the grid's
    Q1 functions there (``face = "+y"`` for a top surface; the outer side of ``axis``), which
    loads the surface as a traction on it does; without, at the points' centres through
    S_vp (the loaded row then carries half the stress: a boundary layer of one point).

    Args:
        traction: the force per reference area at load factor 1 (d,).
        axis: the normal axis of the loaded surface (it sets the facet areas).
        box: (lower, upper) corners: the particles whose reference position lies in it.
        ids: the ids of the particles (instead of ``box``).
        face: act at the points' faces ("+y", "-x", ... on ``axis``), or None (centres).

    Raises:
        GimpxError: bad arguments (at validation: the wrong dimension, no particle chosen).
    """

    name = "particle_traction"

    def __init__(self, traction: Sequence[float], axis: int,
                 box: tuple[Sequence[float], Sequence[float]] | None = None,
                 ids: Sequence[int] | None = None, face: str | None = None) -> None:
        if face is not None and (face not in FACES or "xyz".index(face[1]) != axis):
            raise GimpxError(f"particle_traction face '{face}' must be one of {FACES} on its "
                             f"axis {axis} (or none: the particles' centres).")
        self.face = face
        self.traction = as_vector(traction, "particle_traction traction")
        self.axis = as_int(axis, "particle_traction axis", 0)
        self.particles = _ParticleSet("particle_traction", box, ids)

    def check(self, scene) -> None:
        """Refuse a traction or axis of the wrong dimension and an empty set (collective).

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        dim = scene.grid.dim
        if self.traction.size != dim or not np.all(np.isfinite(self.traction)):
            raise GimpxError(f"particle_traction traction must be a finite {dim}-vector "
                             f"(got {self.traction.tolist()}).")
        if not 0 <= self.axis < dim:
            raise GimpxError(f"particle_traction axis {self.axis} does not exist in {dim}D.")
        self.particles.resolve(scene)

    def areas(self, points, sel) -> Array:
        """Reference facet areas A0_p = V0_p / (2 l0_p[axis]) of the chosen points.

        Args:
            points: this rank's points.
            sel: indices of the chosen points (n_sel,).

        Returns:
            (n_sel,) areas.
        """
        return points.volume0[sel] / (2.0 * points.half_width0[sel, self.axis])

    def external_force(self, grid, points, stencil):
        sel = self.particles.local(points)
        n_nodes = stencil.node_volume.size
        if self.face is None:
            forces = np.zeros((points.count, grid.dim))
            forces[sel] = self.areas(points, sel)[:, None] * self.traction[None, :]
            return map_point_forces(stencil, forces, n_nodes)
        nodes, weights = face_weights(grid, points, sel, self.face)
        area = self.areas(points, sel)
        out = np.zeros((n_nodes, grid.dim))
        for i in range(grid.dim):
            out[:, i] = np.bincount(nodes.ravel(), minlength=n_nodes,
                                    weights=(weights * (area * self.traction[i])[:, None]).ravel())
        return out
