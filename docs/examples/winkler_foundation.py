"""A term written outside gimpx: an elastic Winkler foundation under a body.

The foundation is a bed of independent linear springs of modulus ``k`` (force per unit area
per unit displacement) under the base of the body. gimpx does not know it: the class below
implements the hooks of :class:`gimpx.Term` it needs, and the scene lists it like any effect.

Each point of the base layer (reference position within ``thickness`` of the plane
x[axis] = ``base``) carries the springs of its share of the base area, a_p = v_p / thickness,
acting on its displacement normal to the base, u_p = e . (x_p - X_p). Its force on the grid,
and the stiffness, are

    f_v = sum_p S_vp k a_p u_p e,          K_vw = sum_p S_vp S_wp k a_p e e^T,

where u_p = u_p^n + sum_w S_wp du_w . e splits into the displacement committed at the start
of the step and the grid increment. The points carry u_p^n as state of the term
(``initial_state``; updated in ``commit`` once a step has converged). K is constant within a
load step: the term gives it as constant blocks (``constant_blocks``), whose force K du gimpx
adds to the residual itself, and adds the committed part f^n = sum_p S_vp k a_p u_p^n e in
``residual``. It also tells the check for rigid-body modes which dofs it holds
(``supported_dofs``).

Run it: ``python docs/examples/winkler_foundation.py`` settles an elastic column on the
foundation under its own weight and compares the top with the closed form
u_top = -rho g L / k - rho g L^2 / (2 E).
"""

from __future__ import annotations

import numpy as np

import gimpx


class WinklerFoundation(gimpx.Term):
    """Linear springs of modulus ``k`` under the points within ``thickness`` of the base plane
    x[axis] = ``base``, acting on the displacement normal to it."""

    name = "winkler_foundation"

    def __init__(self, k: float, axis: int, base: float, thickness: float) -> None:
        self.k, self.axis, self.base, self.thickness = float(k), int(axis), base, thickness

    def check(self, scene) -> None:
        if not self.k > 0.0 or not self.thickness > 0.0:
            raise gimpx.GimpxError("winkler_foundation needs k > 0 and thickness > 0.")
        if not 0 <= self.axis < scene.grid.dim:
            raise gimpx.GimpxError(f"winkler_foundation axis {self.axis} is not a grid axis.")

    def initial_state(self, n: int) -> dict[str, np.ndarray]:
        return {"foundation_u": np.zeros(n)}  # u_p^n, the committed normal displacement

    def _springs(self, points):
        """The base layer's points and their spring stiffness k a_p (P,)."""
        layer = np.flatnonzero(np.abs(points.x0[:, self.axis] - self.base) < self.thickness)
        return layer, self.k * points.volume[layer] / self.thickness

    def supported_dofs(self, grid, points, stencil):
        layer, _ = self._springs(points)
        nodes = np.unique(stencil.nodes[layer][stencil.weights[layer] > 0.0])
        return nodes * grid.dim + self.axis

    def constant_blocks(self, step):
        points, stencil, d = step.points, step.stencil, step.grid.dim
        layer, k = self._springs(points)
        if layer.size == 0:
            return None
        S = stencil.weights[layer]  # (P, nn)
        nn = S.shape[1]
        normal = np.zeros((d, d))
        normal[self.axis, self.axis] = 1.0
        blocks = (k[:, None, None] * S[:, :, None] * S[:, None, :])  # (P, nn, nn)
        matrices = np.einsum("pab,ij->paibj", blocks, normal).reshape(-1, nn * d, nn * d)
        return stencil.nodes[layer], matrices

    def residual(self, step, it, r) -> None:
        points, stencil, d = step.points, step.stencil, step.grid.dim
        layer, k = self._springs(points)
        force = np.zeros((stencil.node_volume.size, d))
        u_n = points.state["foundation_u"][layer]
        np.add.at(force[:, self.axis], stencil.nodes[layer].ravel(),
                  (stencil.weights[layer] * (k * u_n)[:, None]).ravel())
        if step.grid.comm.size > 1:
            force = step.assembler.nodal_sum(force)
        r.add(force, self.name, scale=True)

    def commit(self, step, it) -> None:
        du_p = step.stencil.interpolate(it.du)[:, self.axis]  # the step's increment at points
        state = step.points.state
        state["foundation_u"] = state["foundation_u"] + du_p  # a new array, not in place


def column_on_foundation(k: float = 2.0e4, E: float = 1.0e6, height: float = 4.0,
                         cells: int = 16, rho: float = 20.0, g: float = 10.0):
    """A 2D elastic column (nu = 0, rollers on its sides) standing on the foundation; the
    grid ends at the material. Returns the scene and the foundation term."""
    width = height / cells
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [width, height], [1, cells])
    points = gimpx.MaterialPoints.seed(grid, 2, density=rho)
    foundation = WinklerFoundation(k, axis=1, base=0.0, thickness=0.5 * width)
    effects = [gimpx.Gravity([0.0, -g]), gimpx.Dirichlet(0, 0.0, "roller"),
               gimpx.Dirichlet(0, width, "roller"), foundation]
    scene = gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(E, 0.0),
                        effects=effects, move_points=False, loading=gimpx.Loading(steps=2))
    return scene, foundation


def top_settlement_exact(k, E, height, rho, g):
    """u_top = -rho g L / k (the springs carry the weight) - rho g L^2 / (2 E) (the column)."""
    return -rho * g * height / k - rho * g * height**2 / (2.0 * E)


if __name__ == "__main__":
    scene, _ = column_on_foundation()
    solver = scene.run()
    p = solver.points
    top = p.x0[:, 1] > 4.0 - 0.25 / 2
    print(f"top settlement {p.state['foundation_u'][top].mean():.6e}, closed form "
          f"{top_settlement_exact(2.0e4, 1.0e6, 4.0, 20.0, 10.0):.6e}")
