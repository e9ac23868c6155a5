"""Kinematics strategies (small strain, updated-Lagrangian Hencky) and strain operators
(standard, B-bar; F-bar, B-bar's finite-strain counterpart). A scene chooses one
kinematics; the internal-force term uses it."""

from gimpx.kinematics.bbar import BBar, BBarOperator
from gimpx.kinematics.fbar import FBarOperator, fbar_update
from gimpx.kinematics.hencky import Hencky, hencky_update
from gimpx.kinematics.small import FiniteStrain, SmallStrain, StandardOperator, pad3

KINEMATICS = {"small": SmallStrain, "hencky": Hencky}

__all__ = [
    "KINEMATICS",
    "BBar",
    "BBarOperator",
    "FBarOperator",
    "FiniteStrain",
    "Hencky",
    "SmallStrain",
    "StandardOperator",
    "fbar_update",
    "hencky_update",
    "pad3",
]
