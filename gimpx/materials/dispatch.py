"""Several materials in one scene: the named set and the per-material dispatch.

Every material point carries the index of its material, ``MaterialPoints.material`` (N,)
int64, an index into the scene's materials in their order (``MaterialSet.names``). A point
law is evaluated per material on that material's points only, vectorised, by
:func:`by_material`:

    for each material m:   rows = flatnonzero(index == m)
                           out_m = fn(materials[m], *(a[rows] for a in point_arrays))
    out[rows] = out_m      (field by field)

With one material (or when every point has the same one) ``fn`` runs once on the full
arrays, unsliced, so a single-material scene computes exactly what it computed before.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.materials.base import Material

Array = npt.NDArray[np.float64]


class MaterialSet(Material):
    """The named materials of a scene with several (``Scene(material=MaterialSet(...))`` or
    ``[materials.NAME]`` tables in TOML).

    A point's material is ``points.material[p]``, the position of its material in
    :attr:`names`. The set answers the questions the run asks of "the material" (its
    parameters checked, the initial state, whether it is linear, the largest E for the ghost
    penalty's scale, the largest nu for the locking warning); the update itself runs per
    material through :func:`by_material`.

    Args:
        materials: name -> material, in the order of the indices.

    Raises:
        GimpxError: no material, a name that is not a non-empty string, or an entry that is
            not a material.
    """

    name = "material_set"

    def __init__(self, materials: Mapping[str, Material]) -> None:
        if not isinstance(materials, Mapping) or not materials:
            raise GimpxError("a MaterialSet needs at least one material: "
                             "MaterialSet({'soil': gimpx.DruckerPrager(...), ...}).")
        for key, material in materials.items():
            if not isinstance(key, str) or not key:
                raise GimpxError(f"material names must be non-empty strings (got {key!r}).")
            if isinstance(material, MaterialSet) or not hasattr(material, "update"):
                raise GimpxError(f"the material '{key}' must be a gimpx material (with an "
                                 f"update method); got {type(material).__name__}.")
        self.materials: dict[str, Material] = dict(materials)

    @property
    def names(self) -> list[str]:
        """The material names, in the order of the point indices."""
        return list(self.materials)

    @property
    def members(self) -> list[Material]:
        """The materials, in the order of the point indices."""
        return list(self.materials.values())

    @property
    def linear(self) -> bool:  # type: ignore[override]
        """True when every material is linear."""
        return all(getattr(m, "linear", False) for m in self.members)

    @property
    def E(self) -> float:
        """The largest Young's modulus (AttributeError when a material has none)."""
        return max(float(m.E) for m in self.members)

    @property
    def nu(self) -> float | None:
        """The largest Poisson's ratio of the materials that have one (None: none has)."""
        values = [float(m.nu) for m in self.members if getattr(m, "nu", None) is not None]
        return max(values) if values else None

    def index_of(self, name: str) -> int:
        """The index of the material ``name``.

        Args:
            name: a material name.

        Returns:
            Its position in :attr:`names` (the points' index).

        Raises:
            GimpxError: an unknown name (the known ones listed).
        """
        if name not in self.materials:
            from gimpx.errors import unknown_key_error

            raise unknown_key_error("the material of the body", name, self.names)
        return self.names.index(name)

    def check(self) -> None:
        """Check every material's parameters (the error names the material)."""
        for key, material in self.materials.items():
            try:
                material.check()
            except GimpxError as exc:
                raise GimpxError(f"material '{key}': {exc}") from exc

    def initial_state(self, n: int) -> dict[str, Array]:  # noqa: ARG002 - see below
        """Refused: the state of a set depends on which points have which material.

        Args:
            n: the number of points.

        Raises:
            GimpxError: always; use :func:`initial_state` (material, index).
        """
        raise GimpxError("the initial state of several materials needs the points' material "
                         "index: gimpx.materials.dispatch.initial_state(materials, index).")

    def update(self, strain, state, dim):  # noqa: ARG002
        """Refused: a set is evaluated per point with :func:`by_material`.

        Args:
            strain: the trial strain (N, 3, 3).
            state: the committed state.
            dim: 1, 2 or 3.

        Raises:
            GimpxError: always.
        """
        raise GimpxError("several materials are evaluated per point with "
                         "gimpx.materials.dispatch.by_material(materials, points.material, "
                         "fn, ...).")

    def update_elastic(self, elastic_strain, state, dim):  # noqa: ARG002
        """Refused: a set is evaluated per point with :func:`by_material`.

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3).
            state: the committed state.
            dim: 1, 2 or 3.

        Raises:
            GimpxError: always.
        """
        return self.update(elastic_strain, state, dim)


def as_material(material: Any) -> Any:
    """The scene's material as the run uses it: a dict of named materials becomes a
    :class:`MaterialSet`; anything else is returned as it is.

    Args:
        material: a material, a :class:`MaterialSet` or name -> material.

    Returns:
        A material or a :class:`MaterialSet`.
    """
    if isinstance(material, Mapping):
        return MaterialSet(material)
    return material


def members(material: Material) -> list[Material]:
    """The materials the point indices refer to: a set's members, or ``[material]``.

    Args:
        material: a material or a :class:`MaterialSet`.

    Returns:
        The list of materials (index i is material i).
    """
    return material.members if isinstance(material, MaterialSet) else [material]


def material_names(material: Material) -> list[str]:
    """The names of the materials (``["material"]`` for a scene with one)."""
    return material.names if isinstance(material, MaterialSet) else ["material"]


def check_index(material: Material, index: npt.ArrayLike, count: int) -> None:
    """Refuse point material indices that do not name one of the scene's materials.

    Args:
        material: the scene's material or :class:`MaterialSet`.
        index: the points' ``material`` (N,) array.
        count: N, the number of points.

    Raises:
        GimpxError: wrong shape, non-integer values, or an index outside 0 .. n_materials-1.
    """
    index = np.asarray(index)
    n = len(members(material))
    if index.shape != (count,) or index.dtype.kind not in "iu":
        raise GimpxError(f"points.material must be one integer per point, shape ({count},) "
                         f"(got {index.dtype} {index.shape}).")
    bad = (index < 0) | (index >= n)
    if np.any(bad):
        names = material_names(material)
        raise GimpxError(
            f"{int(bad.sum())} point(s) have the material index {int(index[bad][0])}, but the "
            f"scene has {n} material(s) ({', '.join(names)}: indices 0 to {n - 1}). Give the "
            "scene a MaterialSet with a material for every index, or set points.material.")


def initial_state(material: Material, index: npt.ArrayLike) -> dict[str, Array]:
    """The initial state of points with material ``index`` (N,): each material's
    ``initial_state`` on its own points; a key of one material is zero on the others' points.

    Args:
        material: a material or a :class:`MaterialSet`.
        index: (N,) material index of every point.

    Returns:
        name -> (N, ...) arrays.
    """
    index = np.asarray(index)
    mats = members(material)
    if len(mats) == 1:
        return mats[0].initial_state(index.size)
    out: dict[str, Array] = {}
    for m, mat in enumerate(mats):
        rows = np.flatnonzero(index == m)
        for key, value in mat.initial_state(rows.size).items():
            value = np.asarray(value)
            if key not in out:
                out[key] = np.zeros((index.size, *value.shape[1:]), dtype=value.dtype)
            out[key][rows] = value
    return out


def by_material(materials: Sequence[Material] | Material, index: npt.ArrayLike,
                fn: Callable[..., Any], *point_arrays: Any, **fixed: Any) -> Any:
    """Evaluate ``fn`` per material on its own points and gather the results.

    ``fn(material, *sliced, **fixed)`` is called once per material that has points, with every
    entry of ``point_arrays`` restricted to that material's rows: an array (N, ...) is sliced
    on its first axis, a dict of (N, ...) arrays (a state) key by key, None passed as None.
    ``fixed`` is passed unchanged. The results (a dataclass such as
    :class:`gimpx.MaterialResponse`, :class:`gimpx.terms.base.LawResponse` or
    :class:`gimpx.kinematics.hencky.FiniteStrainResponse`, or a single array, or a dict of
    arrays) are scattered back field by field into one result of the same type:

    - an array with one row per point of the material goes to those rows of an (N, ...)
      array; an array of one row (a tangent shared by the material's points, (1, d, d, d, d))
      is broadcast to its rows; when every material returns the same shared array the result
      keeps it as one row;
    - a dict (a state, or extras holding further results) is gathered key by key; a key
      that a material does not return keeps,
      on that material's rows, the value of the same key in the first dict of
      ``point_arrays`` that has it (its committed state), else zero;
    - None stays None (it must then be None for every material); other values (numbers,
      strings) must be equal for every material.

    With a single material, or when every point has the same material, ``fn`` is called once
    on the arrays as given (no copy), so the result is exactly the single-material one.

    Args:
        materials: the materials (index i is ``materials[i]``), or a material / a
            :class:`MaterialSet`.
        index: (N,) int material index of every point.
        fn: ``fn(material, *arrays, **fixed)``.
        *point_arrays: per-point arrays (N, ...), dicts of them, or None.
        **fixed: arguments passed unchanged.

    Returns:
        The gathered result, of the type ``fn`` returns.

    Raises:
        GimpxError: results that cannot be gathered (a field None for some materials only,
            differing non-array values, rows that do not match the material's points).
    """
    if isinstance(materials, Material) and not isinstance(materials, list | tuple):
        materials = members(materials)
    materials = list(materials)
    if len(materials) == 1:  # every index is 0 (a scene's points): no search needed
        return fn(materials[0], *point_arrays, **fixed)
    index = np.asarray(index)
    n = index.shape[0]
    present = np.unique(index) if n else np.zeros(0, dtype=np.int64)
    if present.size <= 1:
        m = int(present[0]) if present.size else 0
        return fn(materials[m], *point_arrays, **fixed)
    rows = [np.flatnonzero(index == m) for m in present]
    results = [fn(materials[int(m)], *(_slice(a, r) for a in point_arrays), **fixed)
               for m, r in zip(present, rows, strict=True)]
    committed = [a for a in point_arrays if isinstance(a, dict)]
    return _gather(results, rows, n, committed, "the result")


def _slice(value: Any, rows: npt.NDArray[np.int64]) -> Any:
    if value is None:
        return None
    if isinstance(value, dict):
        return {k: np.asarray(v)[rows] for k, v in value.items()}
    return np.asarray(value)[rows]


def _gather(results: list, rows: list, n: int, committed: list[dict], where: str) -> Any:
    first = results[0]
    if dataclasses.is_dataclass(first) and not isinstance(first, type):
        values = {f.name: _gather([getattr(r, f.name) for r in results], rows, n, committed,
                                  f"the field '{f.name}'")
                  for f in dataclasses.fields(first)}
        return type(first)(**values)
    if first is None or all(r is None for r in results):
        if any(r is not None for r in results):
            raise GimpxError(f"by_material: {where} is None for some materials only; return "
                             "it for every material or for none.")
        return None
    if isinstance(first, dict):
        keys = list(dict.fromkeys(k for r in results for k in r))
        out = {}
        for key in keys:
            if all(key in r for r in results):  # arrays, or nested results (extras)
                out[key] = _gather([r[key] for r in results], rows, n, committed,
                                   f"{where} '{key}'")
                continue
            base = next((c[key] for c in committed if key in c), None)
            parts = [r[key] if key in r else (None if base is None else np.asarray(base)[i])
                     for r, i in zip(results, rows, strict=True)]
            out[key] = _scatter(parts, rows, n, f"{where} '{key}'")
        return out
    if isinstance(first, np.ndarray) or np.ndim(first) > 0:
        return _scatter(results, rows, n, where)
    if any(r != first for r in results):
        raise GimpxError(f"by_material: {where} differs between the materials ({results}).")
    return first


def _scatter(parts: list, rows: list, n: int, where: str) -> Array:
    """(N, ...) from per-material parts (rows, ...), (1, ...) broadcast, None zero."""
    shaped = [np.asarray(p) for p in parts if p is not None]
    if not shaped:
        return None  # type: ignore[return-value]
    tail = shaped[0].shape[1:]
    if (any(r.size > 1 for r in rows)
            and all(p is not None and np.shape(p)[0] == 1 for p in parts)
            and all(np.array_equal(p, shaped[0]) for p in shaped[1:])):
        return shaped[0]  # one shared value (a linear tangent) for all the points
    dtype = np.result_type(*shaped)
    out = np.zeros((n, *tail), dtype=dtype)
    for part, r in zip(parts, rows, strict=True):
        if part is None:
            continue
        part = np.asarray(part)
        if part.shape[1:] != tail or part.shape[0] not in (1, r.size):
            raise GimpxError(f"by_material: {where} has shape {part.shape} for a material "
                             f"with {r.size} points (expected ({r.size}, *{tail}) or "
                             f"(1, *{tail})).")
        out[r] = part
    return out


__all__ = ["MaterialSet", "as_material", "by_material", "check_index", "initial_state",
           "material_names", "members"]
