"""Validation of a scene: every check before the run, and the prepared run it returns.

:func:`prepare` never changes the scene: it returns a :class:`PreparedScene` holding the
scene's settings, the points this rank owns (in serial the scene's own: a run advances them),
the global point ids, the chosen kinematics and the run's terms (the
material's internal force first, then the scene's effects). Errors name the problem and the
fix; in parallel they are raised on every rank.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.basis.gimp import SCHEMES
from gimpx.errors import GimpxError
from gimpx.kinematics import KINEMATICS, SmallStrain, StandardOperator
from gimpx.materials import locking_warning
from gimpx.materials.dispatch import as_material, check_index
from gimpx.parallel import collectively, distribute, points_per_cell
from gimpx.stencil import Stencil, build_stencil, check_points_in_grid
from gimpx.terms import (
    InternalForce,
    MaterialLaw,
    SmallSupportExtension,
    Term,
    constrained_dofs,
    reaction_labels,
)

LOG = logging.getLogger("gimpx")
#: what becomes of nodes with a sliver of support (Scene.small_supports)
SMALL_SUPPORTS = ("extend", "drop")


@dataclass
class PreparedScene:
    """A validated scene, ready to run (what :meth:`gimpx.Scene.validate` returns).

    Attributes are those of the scene (grid, material, effects, scheme, move_points,
    loading, solver, output, name) plus:

    Attributes:
        source: the scene it was prepared from (unchanged by the validation).
        points: the points this rank owns (the scene's own in serial).
        global_ids: the ids of all points on all ranks (N_global,).
        kinematics: the kinematics strategy (small strain or Hencky).
        internal: the material's internal-force term.
        terms: the run's terms: ``internal`` then the effects, in order.
        reaction_labels: (label, term) of every constraining term.
    """

    source: Any
    grid: Any
    _points: Any
    material: Any
    effects: list
    scheme: str
    move_points: bool
    loading: Any
    solver: Any
    output: Any
    name: str
    global_ids: npt.NDArray[np.int64]
    kinematics: Any
    internal: InternalForce | None = None
    terms: list = field(default_factory=list)
    reaction_labels: list = field(default_factory=list)

    def validate(self) -> PreparedScene:
        """A prepared scene is valid: itself."""
        return self

    @property
    def points(self):
        """The points this rank's run advances; setting them also sets the scene's points
        (a run advances its scene's points: in parallel the scene then holds this rank's
        points)."""
        return self._points

    @points.setter
    def points(self, value) -> None:
        self._points = value
        self.source.points = value

    @property
    def finite_strain(self) -> bool:
        """True when the kinematics is finite strain."""
        return bool(self.kinematics.finite)

    @property
    def active_tolerance(self) -> float:
        """Relative support below which a grid node is inactive (0 when a term stabilises
        small supports)."""
        return 0.0 if any(t.keeps_small_supports for t in self.terms) else 1e-8


def choose_kinematics(scene) -> Any:
    """The kinematics the scene asks for: ``scene.kinematics`` ("small", "hencky" or a
    strategy object) or the one an effect selects (``finite_strain``); small strain when
    neither does. Conflicting choices are refused."""
    chosen = [e.kinematics() for e in scene.effects]
    chosen = [k for k in chosen if k is not None]
    named = scene.kinematics
    if isinstance(named, str):
        if named not in KINEMATICS:
            raise GimpxError(f"unknown kinematics '{named}'; use one of {sorted(KINEMATICS)}.")
        named = KINEMATICS[named]()
    if named is not None:
        chosen.insert(0, named)
    names = sorted({k.name for k in chosen})
    if len(names) > 1:
        raise GimpxError(f"the scene asks for two kinematics ({', '.join(names)}): keep one "
                         "(a 'finite_strain' effect means kinematics = 'hencky').")
    return chosen[0] if chosen else SmallStrain()


def internal_force(scene, kinematics) -> InternalForce:
    """The internal-force term: the kinematics, the strain operator an effect provides (B-bar;
    at finite strain its counterpart, F-bar) or the standard one, and the point law a term
    owns (gradient plasticity) or the material's. At finite strain the kinematics runs the
    material's return map itself, so a term's point law must be a regularisation of it (a
    ``regularisation`` method, as gradient plasticity's :class:`gimpx.gradient.GradientLaw`)."""
    operators = [op for op in (e.strain_operator() for e in scene.effects) if op is not None]
    laws = [law for law in (e.point_law(scene.material) for e in scene.effects)
            if law is not None]
    if len(operators) > 1 or len(laws) > 1:
        raise GimpxError("two effects replace the same part of the internal force (the strain "
                         "operator or the point update): list one of them.")
    if laws and kinematics.finite and not hasattr(laws[0], "regularisation"):
        raise GimpxError("the point update of this effect is implemented at small strain "
                         "only: remove 'finite_strain' or the effect.")
    operator = operators[0] if operators else StandardOperator()
    if kinematics.finite:  # e.g. B-bar becomes F-bar
        finite = getattr(operator, "finite_strain", lambda: None)()
        if finite is None:
            raise GimpxError(f"the strain operator '{operator.name}' has no finite-strain "
                             "form: remove 'finite_strain' or the effect that provides it.")
        operator = finite
    law = laws[0] if laws else MaterialLaw(scene.material)
    select = getattr(operator, "point_law", None)  # an operator may run its own update
    return InternalForce(kinematics, operator, select(law) if select is not None else law)


def prepare(scene) -> PreparedScene:
    """Check every part of ``scene`` and return the prepared run (the scene is unchanged).

    Raises:
        GimpxError: naming the problem and the fix (on every rank in parallel).
    """
    comm = scene.grid.comm
    with collectively(comm):
        kinematics = choose_kinematics(scene)
        _check_settings(scene, kinematics)
        for effect in scene.effects:
            if not isinstance(effect, Term):
                raise GimpxError(f"scene effects must be gimpx terms (gimpx.Term); got "
                                 f"{type(effect).__name__}.")
    check_points_in_grid(scene.grid, scene.points)
    points = distribute(scene.grid, scene.points)
    global_ids = (np.concatenate(comm.allgather(points.ids)) if comm.size > 1 else points.ids)
    run = PreparedScene(scene, scene.grid, points, as_material(scene.material),
                        list(scene.effects),
                        scene.scheme, scene.move_points, scene.loading, scene.solver,
                        scene.output, scene.name, global_ids, kinematics)
    with collectively(comm):
        _check_points(run)
    for effect in run.effects:
        with collectively(comm):
            effect.check(run)
    if run.loading.control is not None:
        with collectively(comm):
            run.loading.control.check(run)
    with collectively(comm):
        run.internal = internal_force(run, kinematics)
    run.terms = [run.internal, *run.effects]
    if (scene.small_supports == "extend"
            and not any(t.keeps_small_supports for t in run.terms)):
        run.terms.append(SmallSupportExtension())
    run.reaction_labels = reaction_labels(run.terms)
    stencil = build_stencil(run.grid, run.points, run.scheme)
    _check_rigid_body_modes(run, stencil)
    _warn_locking(run)
    return run


def _warn_locking(run: PreparedScene) -> None:
    """Log a warning (rank 0) when a near-incompressible material runs with several points
    per cell and no volumetric relaxation (:func:`gimpx.materials.locking_warning`)."""
    relaxed = run.internal.operator.name != "standard"
    message = locking_warning(run.material, relaxed, points_per_cell(run.grid, run.points))
    if message is not None and run.grid.comm.rank == 0:
        LOG.warning(message)


def _check_settings(scene, kinematics) -> None:
    if not isinstance(scene.move_points, bool):
        raise GimpxError(f"move_points must be true or false (got {scene.move_points!r}).")
    if kinematics.finite and not scene.move_points:
        raise GimpxError("finite strain moves the points: remove move_points = false.")
    if scene.small_supports not in SMALL_SUPPORTS:
        raise GimpxError(f"small_supports '{scene.small_supports}' unknown; use one of "
                         f"{', '.join(SMALL_SUPPORTS)}.")
    if scene.scheme not in SCHEMES:
        raise GimpxError(
            f"unknown scheme '{scene.scheme}'; use one of {', '.join(SCHEMES)}."
        )
    if scene.points.dim != scene.grid.dim:
        raise GimpxError(
            f"points are {scene.points.dim}D but the grid is {scene.grid.dim}D."
        )
    material = as_material(scene.material)
    if not hasattr(material, "update"):
        raise GimpxError(f"the scene's material must be a gimpx material (or a MaterialSet of "
                         f"named ones); got {type(material).__name__}.")
    material.check()
    scene.loading.check()
    scene.solver.check()
    scene.output.check()


def _check_points(scene) -> None:
    check_index(scene.material, scene.points.material, scene.points.count)
    for name in ("volume", "mass"):
        values = getattr(scene.points, name)
        bad = ~np.isfinite(values) | (values <= 0.0 if name == "volume" else values < 0.0)
        if np.any(bad):
            raise GimpxError(
                f"{int(bad.sum())} material point(s) have a {'zero or negative' if name == 'volume' else 'negative'} "  # noqa: E501
                f"or non-finite {name}: every point needs a {name} "
                f"{'> 0' if name == 'volume' else '>= 0'}."
            )
    if scene.scheme != "mpm" and np.any(scene.points.half_width <= 0.0):
        raise GimpxError(
            "GIMP points need positive domain half-widths; use scheme 'mpm' for points "
            "without a domain."
        )


def _check_rigid_body_modes(scene, stencil: Stencil) -> None:
    """Every connected piece of material must be held: the constrained dofs of each piece
    (grid nodes linked through particle stencils) must remove all its rigid-body modes;
    dofs that a term supports elastically count as held."""
    dim = scene.grid.dim
    dofs, _ = constrained_dofs(scene.grid, scene.effects, 0.0, 0.0)
    supported = [d for d in (e.supported_dofs(scene.grid, scene.points, stencil)
                               for e in scene.effects)
                 if d is not None]
    if supported:
        dofs = np.union1d(dofs, np.concatenate(supported)).astype(np.int64)
    active = stencil.active_nodes(scene.active_tolerance)
    dofs = dofs[np.repeat(active, dim)[dofs]]
    node_x = scene.grid.space.tabulate_dof_coordinates()[:, :dim]
    centre = scene.grid.lower + 0.5 * (scene.grid.upper - scene.grid.lower)
    scaled = (node_x - centre) / np.max(scene.grid.upper - scene.grid.lower)
    pieces = _material_pieces(stencil, active) if scene.grid.comm.size == 1 else None
    labels = [None] if pieces is None else np.unique(pieces[active])
    for label in labels:
        mine = dofs if label is None else dofs[pieces[dofs // dim] == label]
        nodes, comps = mine // dim, mine % dim
        modes, names = _rigid_body_modes(scaled[nodes], comps, dim)
        gram = scene.grid.comm.allreduce(modes.T @ modes)
        eig, vec = np.linalg.eigh(gram)
        free = eig <= 1e-10 * max(eig.max(initial=0.0), 1.0)
        if np.any(free):
            which = [names[int(np.argmax(np.abs(vec[:, k])))] for k in np.flatnonzero(free)]
            what = "the material"
            if label is not None and len(labels) > 1:
                x = node_x[active & (pieces == label)]
                what = (f"the piece of material spanning {x.min(0).round(6).tolist()} to "
                        f"{x.max(0).round(6).tolist()}")
            raise GimpxError(
                f"the Dirichlet conditions leave {what} free: {', '.join(which)} "
                "(a rigid-body mode). Add a 'dirichlet' effect (fixed or roller) on a grid "
                "plane that this material touches, or connect it to a held body."
            )


def _material_pieces(stencil: Stencil, active: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """Label of the connected piece of material of each grid node: nodes are linked when a
    particle's weights reach both."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    reached = stencil.weights > 0.0
    n_nodes = active.size
    hub = stencil.nodes[np.arange(stencil.nodes.shape[0]), np.argmax(reached, axis=1)]
    rows = np.broadcast_to(hub[:, None], stencil.nodes.shape)[reached]
    cols = stencil.nodes[reached]
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n_nodes, n_nodes))
    return connected_components(graph, directed=False)[1]


def _rigid_body_modes(x: npt.NDArray, comps: npt.NDArray, dim: int):
    """Rigid-body modes evaluated at constrained dofs: (n_dofs, n_modes) and their names."""
    axes = "xyz"
    cols, names = [], []
    for a in range(dim):
        cols.append((comps == a).astype(float))
        names.append(f"translation along {axes[a]}")
    if dim >= 2:
        pairs = [(0, 1)] if dim == 2 else [(1, 2), (2, 0), (0, 1)]
        for i, j in pairs:
            # rotation in the (i, j) plane: u_i = -x_j, u_j = x_i
            col = np.where(comps == i, -x[:, j], 0.0) + np.where(comps == j, x[:, i], 0.0)
            cols.append(col)
            k = 3 - i - j
            names.append(f"rotation about {axes[k]}")
    return np.stack(cols, axis=1), names
