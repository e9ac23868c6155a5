"""Indirect displacement control (arc-length type): follow softening and snap-back.

Under load control the load factor of each step is given; past a limit point Newton has no
solution. Under indirect displacement control (de Borst 1987) the load factor lambda is an
unknown and each step prescribes instead the increment of a displacement measure that grows
monotonically through the failure, for example the opening across a softening zone:

    delta = sum_k s_k u_{p_k} . e,       Delta delta = c . Delta u = prescribed per step,

with u_p = sum_v S_vp u_v interpolated at chosen material points p_k (signs s_k, component e).
The bordered Newton system [K, -f_hat; c^T, 0] is solved with two solves on the same matrix
(``Solver._load_step``): K a = -R, K b = f_hat, delta_lambda = (Delta delta - c.du - c.a)/(c.b).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError


@dataclass
class IndirectControl:
    """Control the measure sum_k signs[k] * u(point ids[k])[component] up to ``total``."""

    ids: Sequence[int]
    signs: Sequence[float]
    component: int
    total: float

    def check(self, scene) -> None:
        ids = np.asarray(self.ids, dtype=np.int64)
        if ids.size == 0 or len(self.signs) != ids.size:
            raise GimpxError("indirect control needs one sign per point id (and >= 1 point).")
        missing = ~np.isin(ids, getattr(scene, "global_ids", scene.points.ids))
        if np.any(missing):
            raise GimpxError(f"indirect control point ids {ids[missing].tolist()} do not exist.")
        if not 0 <= self.component < scene.grid.dim:
            raise GimpxError(f"indirect control component {self.component} is not a grid axis.")
        if not np.isfinite(self.total) or self.total == 0.0:
            raise GimpxError("indirect control 'total' must be finite and nonzero.")
        if not any(e.forces for e in scene.effects):
            raise GimpxError(
                "indirect control scales the external forces by the unknown load factor: the "
                "scene needs a force effect (gravity or point_load)."
            )

    def nodal_vector(self, points, stencil, n_nodes: int, dim: int) -> npt.NDArray:
        """c as a nodal field (n_nodes, dim): sum_k s_k S_v(p_k) on the controlled component."""
        c = np.zeros((n_nodes, dim))
        index = {int(i): k for k, i in enumerate(points.ids)}
        for pid, sign in zip(self.ids, self.signs, strict=True):
            p = index.get(int(pid))
            if p is not None:  # held by this process
                np.add.at(c[:, self.component], stencil.nodes[p], sign * stencil.weights[p])
        return c
