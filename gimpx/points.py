"""Material points as a structure of arrays, and seeding them in a region of the grid."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError, as_float, as_int, as_vector
from gimpx.grid import BackgroundGrid

LOGGER = logging.getLogger("gimpx")

Region = Callable[[npt.NDArray[np.float64]], npt.NDArray[np.bool_]]


@dataclass
class MaterialPoints:
    """Particles: positions, domains, volumes, deformation and stress, one row per point.

    Attributes:
        x: current centres (N, d).
        half_width: current domain half-widths l_p (N, d).
        volume: current volumes (N,).
        mass: masses (N,), constant.
        x0, half_width0, volume0: the same in the reference configuration.
        F: deformation gradient (N, 3, 3).
        stress: Cauchy stress (N, 3, 3).
        strain: small (total) strain, or the logarithmic elastic strain at finite strain
            (N, 3, 3).
        ids: stable ids (N,).
        be: elastic left Cauchy-Green tensor (N, 3, 3), finite strain only.
        material: the index of each point's material (N,) int64: its position in the scene's
            materials (:class:`gimpx.MaterialSet` names, in order); 0 with one material.
        state: internal variables of the material and the terms (name -> (N, ...)).
    """

    x: npt.NDArray[np.float64]
    half_width: npt.NDArray[np.float64]
    volume: npt.NDArray[np.float64]
    mass: npt.NDArray[np.float64]
    x0: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    half_width0: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    volume0: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    F: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    stress: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    strain: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    ids: npt.NDArray[np.int64] = field(default=None)  # type: ignore[assignment]
    be: npt.NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    material: npt.NDArray[np.int64] = field(default=None)  # type: ignore[assignment]
    state: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.x = np.array(self.x, dtype=float, ndmin=2)
        n, dim = self.x.shape
        self.half_width = np.broadcast_to(np.asarray(self.half_width, float), (n, dim)).copy()
        self.volume = np.broadcast_to(np.asarray(self.volume, float), (n,)).copy()
        self.mass = np.broadcast_to(np.asarray(self.mass, float), (n,)).copy()
        self.x0 = self.x.copy() if self.x0 is None else np.asarray(self.x0, float)
        if self.half_width0 is None:
            self.half_width0 = self.half_width.copy()
        if self.volume0 is None:
            self.volume0 = self.volume.copy()
        eye = np.broadcast_to(np.eye(3), (n, 3, 3))
        self.F = eye.copy() if self.F is None else np.asarray(self.F, float)
        self.stress = np.zeros((n, 3, 3)) if self.stress is None else np.asarray(self.stress)
        self.strain = np.zeros((n, 3, 3)) if self.strain is None else np.asarray(self.strain)
        self.ids = np.arange(n, dtype=np.int64) if self.ids is None else np.asarray(self.ids)
        self.be = eye.copy() if self.be is None else np.asarray(self.be, float)
        if self.material is None:
            self.material = np.zeros(n, dtype=np.int64)
        else:
            material = np.asarray(self.material)
            if material.dtype.kind not in "iu" or material.shape not in ((), (n,)):
                raise GimpxError(f"points' material must be an integer index, one per point "
                                 f"or one for all (got {material.dtype} {material.shape}).")
            self.material = np.broadcast_to(material.astype(np.int64), (n,)).copy()

    @property
    def count(self) -> int:
        return int(self.x.shape[0])

    @property
    def dim(self) -> int:
        return int(self.x.shape[1])

    @property
    def displacement(self) -> npt.NDArray[np.float64]:
        return self.x - self.x0

    # -- arrays that travel together (commit/rollback, checkpoint, output) ---------------------
    ARRAYS = ("x", "half_width", "volume", "mass", "x0", "half_width0", "volume0", "F",
              "stress", "strain", "ids", "be", "material")

    def copy(self) -> MaterialPoints:
        """A deep copy of every array and of the state.

        Returns:
            A new :class:`MaterialPoints`.
        """
        out = MaterialPoints(**{k: getattr(self, k).copy() for k in self.ARRAYS})
        out.state = {k: v.copy() for k, v in self.state.items()}
        return out

    def select(self, mask: npt.NDArray[np.bool_]) -> MaterialPoints:
        """The points where ``mask`` holds.

        Args:
            mask: (N,) bool.

        Returns:
            A new :class:`MaterialPoints` with copies of the selected rows.
        """
        out = MaterialPoints(**{k: getattr(self, k)[mask].copy() for k in self.ARRAYS})
        out.state = {k: v[mask].copy() for k, v in self.state.items()}
        return out

    @classmethod
    def concatenate(cls, parts: Sequence[MaterialPoints]) -> MaterialPoints:
        """Several sets of points as one, numbered afresh.

        Args:
            parts: the sets, in order.

        Returns:
            A new :class:`MaterialPoints` (ids 0 .. N-1; the states are not joined).
        """
        out = cls(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in cls.ARRAYS})
        out.ids = np.arange(out.count, dtype=np.int64)
        return out

    # -- seeding ------------------------------------------------------------------------------
    @classmethod
    def seed(
        cls,
        grid: BackgroundGrid,
        points_per_cell: int | Sequence[int],
        density: float,
        region: Region | None = None,
        box: tuple[Sequence[float], Sequence[float]] | None = None,
        clip: bool = False,
        material: int = 0,
    ) -> MaterialPoints:
        """n^d points per cell at the centres of an n^d sub-division of each cell.

        A point is kept when its centre lies in ``box`` (lower, upper) and ``region(x)`` is
        true. Each point's domain is its sub-cell, so domains of full cells tile the material
        with no gaps or overlaps (seed sec. 2.2); volume = product of domain lengths.

        Args:
            grid: the background grid (``lower``, ``spacing``, ``cells``, ``dim``).
            points_per_cell: n, one for all axes or one per axis.
            density: mass per unit volume (>= 0).
            region: optional predicate on the point centres (N, d) -> (N,) bool.
            box: optional (lower, upper) corners of the body, d entries each; it must lie in
                the grid unless ``clip`` is true.
            clip: keep only the part of ``box`` inside the grid instead of refusing a box
                that reaches outside it.
            material: the index of the body's material in the scene's materials
                (:class:`gimpx.MaterialSet`; 0 for a scene with one material).

        Returns:
            The seeded points.

        Raises:
            GimpxError: bad ``points_per_cell``/``density``, a box with upper <= lower, a box
                reaching outside the grid (without ``clip``), or no point seeded.
        """
        dim = grid.dim
        counts = np.atleast_1d(np.asarray(points_per_cell, dtype=object))
        if counts.size not in (1, dim):
            raise GimpxError(f"points_per_cell needs 1 or {dim} entries (got {points_per_cell!r}).")
        try:
            ppc = np.array([as_int(c, "points_per_cell", 1) for c in counts], dtype=np.int64)
        except GimpxError:
            raise GimpxError(
                f"points_per_cell must be a positive integer (got {points_per_cell!r})."
            ) from None
        ppc = np.broadcast_to(ppc, (dim,))
        try:
            density = as_float(density, "density")
        except GimpxError:
            raise GimpxError(f"density must be finite and >= 0 (got {density!r}).") from None
        if density < 0:
            raise GimpxError(f"density must be finite and >= 0 (got {density}).")
        sub = grid.spacing / ppc
        axes = [
            grid.lower[a] + (np.arange(grid.cells[a] * ppc[a]) + 0.5) * sub[a] for a in range(dim)
        ]
        x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
        keep = np.ones(x.shape[0], dtype=bool)
        if not isinstance(clip, bool | np.bool_):
            raise GimpxError(f"the body's clip must be true or false (got {clip!r}).")
        if box is not None:
            lo, hi = (as_vector(b, f"the body box {name}", dim)
                      for b, name in zip(box, ("lower", "upper"), strict=True))
            _check_box(grid, lo, hi, clip)
            keep &= np.all((x >= lo) & (x <= hi), axis=1)
        if region is not None:
            inside = np.asarray(region(x), dtype=bool)
            if inside.shape != (x.shape[0],):
                raise GimpxError(
                    "region(x) must return one boolean per point: shape "
                    f"({x.shape[0]},), got {inside.shape}."
                )
            keep &= inside
        x = x[keep]
        if x.shape[0] == 0:
            raise GimpxError("the seeding region holds no points: check the box/region.")
        volume = float(np.prod(sub))
        if isinstance(material, bool) or not isinstance(material, int | np.integer) \
                or material < 0:
            raise GimpxError(f"the body's material index must be an integer >= 0 "
                             f"(got {material!r}).")
        return cls(x=x, half_width=sub / 2.0, volume=volume, mass=density * volume,
                   material=int(material))


def _check_box(grid: BackgroundGrid, lower: npt.NDArray[np.float64],
               upper: npt.NDArray[np.float64], clip: bool) -> None:
    """Refuse a body box (lower, upper), (d,) each, that is empty or reaches outside the grid
    (by more than 1e-9 of a cell, for rounding); with ``clip`` only an empty box is refused
    and the clipping is logged (INFO)."""
    if np.any(upper <= lower):
        raise GimpxError(
            f"the body box upper {upper.tolist()} must exceed its lower {lower.tolist()} on "
            "every axis: swap or fix the corners."
        )
    grid_lower = np.asarray(grid.lower, dtype=float)
    grid_upper = grid_lower + np.asarray(grid.cells) * np.asarray(grid.spacing, dtype=float)
    tol = 1e-9 * np.asarray(grid.spacing, dtype=float)
    outside = (lower < grid_lower - tol) | (upper > grid_upper + tol)
    if np.any(outside) and clip:
        LOGGER.info("the body box from %s to %s is clipped to the grid from %s to %s",
                    lower.tolist(), upper.tolist(), grid_lower.tolist(), grid_upper.tolist())
    elif np.any(outside):
        axes = ", ".join(str(a) for a in np.flatnonzero(outside))
        raise GimpxError(
            f"the body box from {lower.tolist()} to {upper.tolist()} reaches outside the grid "
            f"from {grid_lower.tolist()} to {grid_upper.tolist()} (axis {axes}); the part "
            "outside would be dropped. Shrink the box to the grid, enlarge the grid, or ask "
            "for the clipping explicitly (clip = true in the [[body]], or seed(..., "
            "clip=True))."
        )
