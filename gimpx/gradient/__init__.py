"""Gradient elasto-plasticity (seed sec. 3.2): the term (:mod:`~gimpx.gradient.model`: the
Hermite multiplier field, the point update, the multiplier residual, Kuhn-Tucker) and the
coupled blocks with their compiled twin (:mod:`~gimpx.gradient.kernels`)."""

from gimpx.gradient.model import (
    FIELD,
    UNLOADING,
    GradientPlasticity,
    GradientResponse,
    cell_mean,
    gradient_update,
    initial_gradient_state,
    plastic_set,
)

__all__ = [
    "FIELD",
    "UNLOADING",
    "GradientPlasticity",
    "GradientResponse",
    "cell_mean",
    "gradient_update",
    "initial_gradient_state",
    "plastic_set",
]
