"""Gradient elasto-plasticity (seed sec. 3.2) in its micromorphic form: the term
(:mod:`~gimpx.gradient.model`: the Hermite field of the nonlocal multiplier, the regularised
point law, the micro-force balance, the Kuhn-Tucker report) and the coupled blocks with their
compiled twin (:mod:`~gimpx.gradient.kernels`)."""

from gimpx.gradient.model import (
    FIELD,
    MODULUS_FACTOR,
    GradientLaw,
    GradientPlasticity,
    KuhnTucker,
    initial_gradient_state,
)

__all__ = [
    "FIELD",
    "MODULUS_FACTOR",
    "GradientLaw",
    "GradientPlasticity",
    "KuhnTucker",
    "initial_gradient_state",
]
