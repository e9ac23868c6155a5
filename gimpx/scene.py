"""A scene: grid, points, material, effects, loading, solver and output settings.

Build it in Python (``Scene(grid=..., points=..., ...)``) or from a TOML file
(:func:`Scene.from_toml`). ``validate()`` checks everything before a run; only the effects a
scene lists are assembled.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.basis.gimp import SCHEMES
from gimpx.control import IndirectControl
from gimpx.effects import (
    BBar,
    Dirichlet,
    Effect,
    FiniteStrain,
    GhostPenalty,
    Gravity,
    PointLoad,
    Traction,
)
from gimpx.errors import ConvergenceError, GimpxError, as_int, as_vector, unknown_key_error
from gimpx.gradient import GradientPlasticity
from gimpx.grid import BackgroundGrid, flat_index
from gimpx.materials import LinearElastic, Material, VonMises
from gimpx.points import MaterialPoints
from gimpx.solver import Solver, SolverSettings
from gimpx.stencil import Stencil, build_stencil, check_points_in_grid

MATERIALS: dict[str, type] = {"linear_elastic": LinearElastic, "von_mises": VonMises}
EFFECTS: dict[str, type] = {
    "gravity": Gravity,
    "point_load": PointLoad,
    "dirichlet": Dirichlet,
    "finite_strain": FiniteStrain,
    "gradient_plasticity": GradientPlasticity,
    "ghost_penalty": GhostPenalty,
    "bbar": BBar,
    "traction": Traction,
}


def register_material(name: str, cls: type) -> None:
    """Make a material class available to TOML scenes as ``type = name``."""
    MATERIALS[name] = cls


def register_effect(name: str, cls: type) -> None:
    """Make an effect class available to TOML scenes as ``type = name``."""
    EFFECTS[name] = cls


@dataclass
class Loading:
    """Load factors of the steps: ``steps`` equal increments to 1, or explicit ``factors``.

    With ``control`` (:class:`gimpx.control.IndirectControl`) the steps prescribe the controlled
    displacement measure instead (``steps`` equal increments to ``control.total``) and the load
    factor is solved for.
    """

    steps: int = 1
    factors_: Sequence[float] | None = None
    control: IndirectControl | None = None

    def factors(self) -> npt.NDArray[np.float64]:
        """The path parameter at the end of each step (load factor, or controlled measure)."""
        if self.factors_ is not None:
            return np.asarray(self.factors_, dtype=float)
        end = 1.0 if self.control is None else self.control.total
        return np.linspace(0.0, end, self.steps + 1)[1:]

    def check(self) -> None:
        if self.factors_ is None:
            try:
                as_int(self.steps, "loading steps", 1)
            except GimpxError:
                raise GimpxError(
                    f"loading steps must be a positive integer (got {self.steps!r})."
                ) from None
        elif isinstance(self.factors_, str) or np.ndim(self.factors_) != 1:
            raise GimpxError(f"loading factors must be a list of numbers (got {self.factors_!r}).")
        f = as_vector(self.factors(), "loading factors")
        if f.size == 0:
            raise GimpxError("loading factors must be a non-empty list of finite numbers.")


@dataclass
class OutputSettings:
    """Where and how often to write (``directory`` None: no files)."""

    directory: str | None = None
    every: int = 1
    grid_fields: bool = True
    checkpoint: bool = True

    def check(self) -> None:
        try:
            as_int(self.every, "output every", 1)
        except GimpxError:
            raise GimpxError(
                f"output every must be a positive integer (got {self.every!r})."
            ) from None
        if not isinstance(self.grid_fields, bool) or not isinstance(self.checkpoint, bool):
            raise GimpxError("output grid_fields and checkpoint must be true or false.")


@dataclass
class Scene:
    grid: BackgroundGrid
    points: MaterialPoints
    material: Material
    effects: list[Effect] = field(default_factory=list)
    scheme: str = "ugimp"
    move_points: bool = True
    loading: Loading = field(default_factory=Loading)
    solver: SolverSettings = field(default_factory=SolverSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    name: str = "scene"

    # -- validation ----------------------------------------------------------------------------
    def validate(self) -> Scene:
        """Check every part of the scene; raise GimpxError naming the problem and the fix.

        In parallel the checks run collectively (every rank raises the same error) and the
        points end up distributed: each rank keeps those in the cells it owns."""
        from gimpx.parallel import collectively, distribute

        comm = self.grid.comm
        with collectively(comm):
            self._check_settings()
        check_points_in_grid(self.grid, self.points)
        self.points = distribute(self.grid, self.points)
        with collectively(comm):
            self._check_points()
        self.global_ids = (np.concatenate(comm.allgather(self.points.ids)) if comm.size > 1
                           else self.points.ids)
        for effect in self.effects:
            with collectively(comm):
                effect.check(self)
        if self.loading.control is not None:
            with collectively(comm):
                self.loading.control.check(self)
        stencil = build_stencil(self.grid, self.points, self.scheme)
        self._check_rigid_body_modes(stencil)
        return self

    def _check_settings(self) -> None:
        if not isinstance(self.move_points, bool):
            raise GimpxError(f"move_points must be true or false (got {self.move_points!r}).")
        if self.finite_strain and not self.move_points:
            raise GimpxError("finite strain moves the points: remove move_points = false.")
        if self.scheme not in SCHEMES:
            raise GimpxError(
                f"unknown scheme '{self.scheme}'; use one of {', '.join(SCHEMES)}."
            )
        if self.points.dim != self.grid.dim:
            raise GimpxError(
                f"points are {self.points.dim}D but the grid is {self.grid.dim}D."
            )
        self.material.check()
        self.loading.check()
        self.solver.check()
        self.output.check()

    def _check_points(self) -> None:
        for name in ("volume", "mass"):
            values = getattr(self.points, name)
            bad = ~np.isfinite(values) | (values <= 0.0 if name == "volume" else values < 0.0)
            if np.any(bad):
                raise GimpxError(
                    f"{int(bad.sum())} material point(s) have a {'zero or negative' if name == 'volume' else 'negative'} "  # noqa: E501
                    f"or non-finite {name}: every point needs a {name} "
                    f"{'> 0' if name == 'volume' else '>= 0'}."
                )
        if self.scheme != "mpm" and np.any(self.points.half_width <= 0.0):
            raise GimpxError(
                "GIMP points need positive domain half-widths; use scheme 'mpm' for points "
                "without a domain."
            )

    def _check_rigid_body_modes(self, stencil: Stencil) -> None:
        """Every connected piece of material must be held: the constrained dofs of each piece
        (grid nodes linked through particle stencils) must remove all its rigid-body modes."""
        dim = self.grid.dim
        dofs, _ = self.constrained_dofs(stencil, 0.0, 0.0)
        active = stencil.active_nodes(self.active_tolerance)
        dofs = dofs[np.repeat(active, dim)[dofs]]
        node_x = self.grid.space.tabulate_dof_coordinates()[:, :dim]
        centre = self.grid.lower + 0.5 * (self.grid.upper - self.grid.lower)
        scaled = (node_x - centre) / np.max(self.grid.upper - self.grid.lower)
        pieces = _material_pieces(stencil, active) if self.grid.comm.size == 1 else None
        labels = [None] if pieces is None else np.unique(pieces[active])
        for label in labels:
            mine = dofs if label is None else dofs[pieces[dofs // dim] == label]
            nodes, comps = mine // dim, mine % dim
            modes, names = _rigid_body_modes(scaled[nodes], comps, dim)
            gram = self.grid.comm.allreduce(modes.T @ modes)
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

    # -- what the solver asks ----------------------------------------------------------------
    @property
    def active_tolerance(self) -> float:
        """Relative support below which a grid node is inactive (0 with the ghost penalty)."""
        return 0.0 if any(getattr(e, "stiffens", False) for e in self.effects) else 1e-8

    @property
    def finite_strain(self) -> bool:
        """True when the scene lists the finite-strain effect."""
        return any(isinstance(e, FiniteStrain) for e in self.effects)

    def external_force(self, stencil: Stencil) -> npt.NDArray[np.float64]:
        """Total nodal external force at load factor 1 from the listed effects."""
        total = np.zeros((stencil.node_volume.size, self.grid.dim))
        for effect in self.effects:
            if effect.forces:
                total += effect.external_force(self.grid, self.points, stencil)
        return total

    def _effect_dofs(self, effect: Effect, lam_n: float = 0.0, lam: float = 0.0):
        """Local dofs constrained by one effect (on this process) and their increments."""
        dim = self.grid.dim
        dofs, values = [], []
        for c in effect.constraints(self.grid, lam_n, lam):
            nodes = self.grid.node_of_lattice[c.lattice]
            here = nodes >= 0
            dofs.append(nodes[here] * dim + c.component)
            values.append(c.value[here])
        return dofs, values

    def reaction_groups(self, stencil: Stencil) -> list[tuple[str, npt.NDArray[np.int64]]]:
        """Per Dirichlet effect: a label and its local constrained dofs (for reactions)."""
        return [(f"{effect.name}_{i}", np.concatenate(self._effect_dofs(effect)[0]))
                for i, effect in enumerate(self.effects) if effect.constrains]

    def constrained_dofs(
        self, stencil: Stencil, lam_n: float, lam: float
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Local constrained dofs and their prescribed increments from load factor lam_n to lam."""
        dof_list, value_list = [], []
        for effect in self.effects:
            if effect.constrains:
                dofs, values = self._effect_dofs(effect, lam_n, lam)
                dof_list += dofs
                value_list += values
        if not dof_list:
            return np.zeros(0, np.int64), np.zeros(0)
        dofs = np.concatenate(dof_list)
        values = np.concatenate(value_list)
        # a dof named twice keeps its last value
        unique, last = np.unique(dofs[::-1], return_index=True)
        return unique, values[::-1][last]

    # -- running -------------------------------------------------------------------------------
    def run(self, directory: str | Path | None = None, progress=None) -> Solver:
        """Validate, then run every load step, writing output when a directory is given."""
        from gimpx.io import OutputWriter

        self.validate()
        if directory is not None:
            self.output.directory = str(directory)
        writer = None
        if self.output.directory:
            writer = OutputWriter(self, checkpoint=self.output.checkpoint)
        solver = Solver(self, writer=writer, progress=progress)
        try:
            solver.run()
        except (GimpxError, ConvergenceError) as exc:
            if writer is not None:
                writer.close(solver, error=str(exc))
                writer = None
            raise
        finally:
            if writer is not None:
                writer.close(solver)
        return solver

    # -- TOML ----------------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> Scene:
        with open(path, "rb") as fh:
            try:
                data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as exc:
                raise GimpxError(f"{path}: not valid TOML: {exc}") from exc
        scene = cls.from_dict(data)
        scene.name = Path(path).stem
        return scene

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        _check_keys("the scene", data, SCENE_KEYS, required=("grid", "material", "body"))
        grid_cfg = _section(data, "grid", ("lower", "upper", "cells", "ghost_layers"),
                            ("lower", "upper", "cells"))
        bodies = data["body"] if isinstance(data["body"], list) else [data["body"]]
        grid = BackgroundGrid.box(grid_cfg["lower"], grid_cfg["upper"], grid_cfg["cells"],
                                  ghost_layers=grid_cfg.get("ghost_layers", 1),
                                  cell_weights=_particle_weights(grid_cfg, bodies))
        if not bodies:
            raise GimpxError("the scene needs at least one [[body]] of material points.")
        parts = []
        for i, body in enumerate(bodies):
            _check_keys(f"[[body]] {i + 1}", body, ("points_per_cell", "density", "box"),
                        required=("points_per_cell", "density"))
            box = body.get("box")
            if box is not None:
                _check_keys(f"[[body]] {i + 1} box", box, ("lower", "upper"),
                            required=("lower", "upper"))
                box = (box["lower"], box["upper"])
            parts.append(MaterialPoints.seed(grid, body["points_per_cell"], body["density"],
                                             box=box))
        points = parts[0] if len(parts) == 1 else MaterialPoints.concatenate(parts)
        material = _build("material", data["material"], MATERIALS)
        effects = [_build("effects", e, EFFECTS) for e in data.get("effects", [])]
        method = _section(data, "method", ("scheme", "move_points"))
        loading = _section(data, "loading", ("steps", "factors", "control"))
        control = loading.get("control")
        if control is not None:
            _check_keys("[loading] control", control, ("ids", "signs", "component", "total"),
                        required=("ids", "signs", "component", "total"))
            control = IndirectControl(**control)
        solver = _section(data, "solver", ("rtol", "max_iterations", "max_cuts", "petsc_options"))
        output = _section(data, "output", ("directory", "every", "grid_fields", "checkpoint"))
        return cls(
            grid=grid,
            points=points,
            material=material,
            effects=effects,
            scheme=method.get("scheme", "ugimp"),
            move_points=method.get("move_points", True),
            loading=Loading(steps=loading.get("steps", 1), factors_=loading.get("factors"),
                            control=control),
            solver=SolverSettings(**solver),
            output=OutputSettings(**output),
        )


def _particle_weights(grid_cfg: dict, bodies: list) -> npt.NDArray[np.float64] | None:
    """Under MPI: the number of particles the bodies will seed in each cell, so that the ranks
    get equal shares of particles rather than of cells (None in serial, or when the input is
    invalid: the grid and the bodies then report their own errors)."""
    from types import SimpleNamespace

    from gimpx._dolfinx import MPI

    if MPI.COMM_WORLD.size == 1:
        return None
    try:
        lower = np.asarray(grid_cfg["lower"], dtype=float)
        cells = np.asarray(grid_cfg["cells"], dtype=np.int64)
        spacing = (np.asarray(grid_cfg["upper"], dtype=float) - lower) / cells
        lattice = SimpleNamespace(lower=lower, spacing=spacing, cells=cells, dim=lower.size)
        counts = np.zeros(int(np.prod(cells)))
        for body in bodies:
            box = body.get("box")
            box = None if box is None else (box["lower"], box["upper"])
            x = MaterialPoints.seed(lattice, body["points_per_cell"], body["density"], box=box).x
            ijk = np.clip(np.floor((x - lower) / spacing).astype(np.int64), 0, cells - 1)
            counts += np.bincount(flat_index(ijk, cells), minlength=counts.size)
    except Exception:  # noqa: BLE001 - invalid input is reported by the grid and the bodies
        return None
    return counts if counts.sum() > 0 else None


SCENE_KEYS = ("grid", "body", "material", "effects", "method", "loading", "solver", "output")


def _check_keys(where: str, data: Any, allowed: Sequence[str], required: Sequence[str] = ()):
    if not isinstance(data, dict):
        raise GimpxError(f"{where} must be a table (got {type(data).__name__}).")
    for key in data:
        if key not in allowed:
            raise unknown_key_error(where, key, allowed)
    for key in required:
        if key not in data:
            raise GimpxError(f"{where} needs the key '{key}'.")


def _section(data, name, allowed, required=()) -> dict:
    section = data.get(name, {})
    _check_keys(f"[{name}]", section, allowed, required)
    return dict(section)


def _build(where: str, cfg: dict, registry: dict[str, type]):
    """Instantiate ``registry[cfg['type']]`` with the other keys, checking them by name."""
    import inspect

    if not isinstance(cfg, dict) or "type" not in cfg:
        raise GimpxError(f"each [{where}] entry needs a 'type' (one of {sorted(registry)}).")
    kind = cfg["type"]
    if not isinstance(kind, str):
        raise GimpxError(f"[{where}] type must be a name, one of {sorted(registry)} "
                         f"(got {kind!r}).")
    if kind not in registry:
        raise unknown_key_error(f"[{where}] type", kind, registry)
    cls = registry[kind]
    params = {k: v for k, v in cfg.items() if k != "type"}
    allowed = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    _check_keys(f"[{where}] type '{kind}'", params, allowed)
    try:
        return cls(**params)
    except (TypeError, ValueError) as exc:
        raise GimpxError(f"[{where}] type '{kind}': bad parameter value ({exc}).") from exc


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
