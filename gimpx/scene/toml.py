"""Scenes from TOML: the schema, the registries of material and effect names, the parsing.

Every table and key is checked by name before anything is built, with a close-match
suggestion for a misspelt one (:func:`gimpx.errors.unknown_key_error`).
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError, unknown_key_error
from gimpx.gradient import GradientPlasticity
from gimpx.grid import BackgroundGrid, flat_index
from gimpx.kinematics import BBar, FiniteStrain
from gimpx.materials import DruckerPrager, LinearElastic, MohrCoulomb, VonMises
from gimpx.points import MaterialPoints
from gimpx.scene.settings import Loading, OutputSettings
from gimpx.solver import SolverSettings
from gimpx.solver.control import IndirectControl
from gimpx.terms import (
    Dirichlet,
    Geostatic,
    GhostPenalty,
    Gravity,
    ParticleDisplacement,
    ParticleTraction,
    PointLoad,
    SmallSupportExtension,
    Traction,
)

MATERIALS: dict[str, type] = {"linear_elastic": LinearElastic, "von_mises": VonMises,
                              "drucker_prager": DruckerPrager, "mohr_coulomb": MohrCoulomb}
EFFECTS: dict[str, type] = {
    "gravity": Gravity,
    "point_load": PointLoad,
    "dirichlet": Dirichlet,
    "finite_strain": FiniteStrain,
    "gradient_plasticity": GradientPlasticity,
    "ghost_penalty": GhostPenalty,
    "small_support_extension": SmallSupportExtension,
    "bbar": BBar,
    "traction": Traction,
    "particle_displacement": ParticleDisplacement,
    "particle_traction": ParticleTraction,
    "geostatic": Geostatic,
}

#: keys an effect no longer takes, with what replaced them: (type, key) -> the fix
REMOVED_KEYS: dict[tuple[str, str], str] = {
    ("gradient_plasticity", "form"): "the micromorphic model has one form (the micro-force "
    "balance, docs/gradient_plasticity.md): remove the key",
    ("gradient_plasticity", "plastic_strain"): "each point's return map gives its own plastic "
    "strain now (docs/gradient_plasticity.md): remove the key",
}


def register_material(name: str, cls: type) -> None:
    """Make a material class available to TOML scenes as ``type = name``.

    Args:
        name: the TOML name.
        cls: a :class:`gimpx.Material` subclass (its constructor's arguments are the keys).
    """
    MATERIALS[name] = cls


def register_effect(name: str, cls: type) -> None:
    """Make an effect (a :class:`gimpx.Term`) available to TOML scenes as ``type = name``.

    Args:
        name: the TOML name.
        cls: a :class:`gimpx.Term` subclass (its constructor's arguments are the keys).
    """
    EFFECTS[name] = cls


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML table of a scene file (GimpxError when it is not valid TOML)."""
    with open(path, "rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise GimpxError(f"{path}: not valid TOML: {exc}") from exc


def scene_arguments(data: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :class:`gimpx.Scene` described by a TOML table.

    Every key is checked by name (close matches suggested); the grid is built and the bodies
    are seeded here.

    Args:
        data: the parsed TOML table of a scene.

    Returns:
        grid, points, material, effects, scheme, kinematics, move_points, loading, solver and
        output, as :class:`gimpx.Scene` takes them.
    """
    _check_keys("the scene", data, SCENE_KEYS, required=("grid", "body"))
    material, names = _materials(data)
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
        _check_keys(f"[[body]] {i + 1}", body,
                    ("points_per_cell", "density", "box", "clip", "material"),
                    required=("points_per_cell", "density"))
        index = _body_material(i, body, names)
        box = body.get("box")
        if box is not None:
            _check_keys(f"[[body]] {i + 1} box", box, ("lower", "upper"),
                        required=("lower", "upper"))
            box = (box["lower"], box["upper"])
        parts.append(MaterialPoints.seed(grid, body["points_per_cell"], body["density"],
                                         box=box, clip=body.get("clip", False),
                                         material=index))
    points = parts[0] if len(parts) == 1 else MaterialPoints.concatenate(parts)
    effects = [_build("effects", e, EFFECTS) for e in data.get("effects", [])]
    method = _section(data, "method", ("scheme", "move_points", "kinematics", "small_supports"))
    loading = _section(data, "loading", ("steps", "factors", "control"))
    control = loading.get("control")
    if control is not None:
        _check_keys("[loading] control", control, ("ids", "signs", "component", "total"),
                    required=("ids", "signs", "component", "total"))
        control = IndirectControl(**control)
    solver = _section(data, "solver", ("rtol", "max_iterations", "stagnation", "max_cuts",
                                        "line_search", "predictor", "adaptive", "easy",
                                        "growth", "petsc_options"))
    output = _section(data, "output", ("directory", "every", "grid_fields", "checkpoint"))
    return dict(
        grid=grid,
        points=points,
        material=material,
        effects=effects,
        scheme=method.get("scheme", "ugimp"),
    kinematics=method.get("kinematics"),
        move_points=method.get("move_points", True),
        small_supports=method.get("small_supports", "extend"),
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
            x = MaterialPoints.seed(lattice, body["points_per_cell"], body["density"], box=box,
                                   clip=body.get("clip", False)).x
            ijk = np.clip(np.floor((x - lower) / spacing).astype(np.int64), 0, cells - 1)
            counts += np.bincount(flat_index(ijk, cells), minlength=counts.size)
    except Exception:  # noqa: BLE001 - invalid input is reported by the grid and the bodies
        return None
    return counts if counts.sum() > 0 else None


SCENE_KEYS = ("grid", "body", "material", "materials", "effects", "method", "loading", "solver",
              "output")


def _materials(data: dict) -> tuple[Any, list[str] | None]:
    """The scene's material (one ``[material]`` table) or :class:`gimpx.MaterialSet` (named
    ``[materials.NAME]`` tables), and the names (None for the single table)."""
    from gimpx.materials.dispatch import MaterialSet

    if "material" in data and "materials" in data:
        raise GimpxError("the scene has both a [material] table and [materials.NAME] tables: "
                         "keep one (name every material in [materials.NAME] when there are "
                         "several).")
    if "material" in data:
        return _build("material", data["material"], MATERIALS), None
    if "materials" not in data:
        raise GimpxError("the scene needs a [material] table (or [materials.NAME] tables, one "
                         "per material, with [[body]] material = \"NAME\").")
    tables = data["materials"]
    if not isinstance(tables, dict) or not tables or not all(
            isinstance(t, dict) for t in tables.values()):
        raise GimpxError("[materials] must hold one table per material, [materials.NAME] "
                         "with its type and parameters (e.g. [materials.soil] type = "
                         "\"mohr_coulomb\").")
    built = {name: _build(f"materials.{name}", table, MATERIALS)
             for name, table in tables.items()}
    return MaterialSet(built), list(built)


def _body_material(i: int, body: dict, names: list[str] | None) -> int:
    """The material index of the (i+1)-th body: the position of its ``material`` name."""
    name = body.get("material")
    if names is None:
        if name is not None:
            raise GimpxError(f"[[body]] {i + 1} names the material {name!r}, but the scene has "
                             "a single [material] table: remove the body's material, or name "
                             "the materials in [materials.NAME] tables.")
        return 0
    if name is None:
        if len(names) == 1:
            return 0
        raise GimpxError(f"[[body]] {i + 1} has no material, and the scene has several "
                         f"({', '.join(names)}): add material = \"NAME\" to the body.")
    if not isinstance(name, str) or name not in names:
        import difflib

        close = difflib.get_close_matches(str(name), names, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        raise GimpxError(f"[[body]] {i + 1} has the material {name!r}, which is not one of "
                         f"the scene's [materials] ({', '.join(names)}).{hint}")
    return names.index(name)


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
    for key in params:
        if (kind, key) in REMOVED_KEYS:
            raise GimpxError(f"[{where}] type '{kind}' has no key '{key}' any more: "
                             f"{REMOVED_KEYS[kind, key]}.")
    signature = inspect.signature(cls.__init__).parameters
    allowed = [p for p in signature if p != "self"]
    required = [name for name, p in signature.items()
                if name != "self" and p.default is inspect.Parameter.empty
                and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    _check_keys(f"[{where}] type '{kind}'", params, allowed, required)
    try:
        return cls(**params)
    except (TypeError, ValueError) as exc:
        raise GimpxError(f"[{where}] type '{kind}': bad parameter value ({exc}).") from exc
