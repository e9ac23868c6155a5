"""The warning for plastic flow that locks with several points per cell."""

from __future__ import annotations

from gimpx.materials.patch_dilatancy import patch_return_of


def plastic_locking_warning(material: object, uses_bbar: bool, points_per_cell: float,
                            averaged_dilatancy: bool = False) -> str | None:
    """The warning for plastic flow that will lock with several points per cell, or None.

    Plastic flow constrains the volume change at every point: isochoric for von Mises and
    for Drucker-Prager / Mohr-Coulomb with a zero dilation angle, tied to the plastic shear
    for a positive one. With several points per cell the Q1 grid cannot meet these
    constraints, and limit loads and factors of safety come out too high: on the slope of
    docs/materials.md with 2 x 2 points per cell and psi = 0, F = 1.734 on H/h = 10 against
    1.384 (+25 %), and +0.2 % on H/h = 20 with B-bar over the cells. B-bar relaxes the
    isochoric constraint; the dilatant one stays in part (associated flow with B-bar: +5.9 %
    on the slope at H/h = 20, +7.7 to +17.1 % on the footing at h = B/16) unless B-bar also
    averages the plastic dilatancy (``dilatancy = "patch"``,
    :mod:`gimpx.materials.patch_dilatancy`, for Drucker-Prager and Mohr-Coulomb).

    Args:
        material: the scene's material (a :class:`gimpx.materials.dispatch.MaterialSet` is
            read material by material); plastic materials are those with a
            ``yield_function``.
        uses_bbar: whether the scene has the ``bbar`` effect.
        points_per_cell: the mean number of material points per occupied cell.
        averaged_dilatancy: whether B-bar averages the plastic dilatancy too.

    Returns:
        The message when a plastic material runs with more than one point per cell and
        without B-bar, or with B-bar and a positive dilation angle that is not averaged;
        otherwise None.
    """
    if not points_per_cell > 1.0:
        return None
    materials = getattr(material, "materials", None)
    parts = list(materials.values()) if isinstance(materials, dict) else [material]
    plastic = [m for m in parts if callable(getattr(m, "yield_function", None))]
    if not plastic:
        return None
    if not uses_bbar:
        averaging = any(float(getattr(m, "dilation_angle", 0.0) or 0.0) > 0.0
                        and patch_return_of(m) is not None for m in plastic)
        effect = ("type = \"bbar\", patch = \"centre\", dilatancy = \"patch\"" if averaging
                  else "type = \"bbar\", patch = \"cell\"")
        return (f"a plastic material ({type(plastic[0]).__name__}) with {points_per_cell:g} "
                "points per cell and no B-bar: the grid locks once the material flows, and "
                "limit loads and factors of safety come out too high (+25 % on the slope of "
                "docs/materials.md with 2 x 2 points per cell). Add the B-bar effect "
                f"([[effects]] {effect}), or seed one point per cell.")
    dilatant = [m for m in plastic if float(getattr(m, "dilation_angle", 0.0) or 0.0) > 0.0
                and not (averaged_dilatancy and patch_return_of(m) is not None)]
    if dilatant:
        psi = float(dilatant[0].dilation_angle)
        remedy = ("add dilatancy = \"patch\" (with patch = \"centre\") to the bbar effect, "
                  "which averages the plastic dilatancy over B-bar's patches"
                  if patch_return_of(dilatant[0]) is not None
                  else "use a smaller dilation angle or one point per cell")
        return (f"a dilatant material (dilation angle {psi:g} degrees) with "
                f"{points_per_cell:g} points per cell: even with B-bar the dilatancy "
                "constrains the grid, and limit loads come out too high (associated flow with "
                "2 x 2 points per cell and B-bar: +5.9 % on the slope of docs/materials.md at "
                f"H/h = 20, +7.7 to +17.1 % on its footing at h = B/16). For a limit load "
                f"{remedy}.")
    return None
