"""The settings of a scene: loading (load factors or indirect control) and output."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError, as_int, as_vector
from gimpx.rundir import check_run_size
from gimpx.solver.control import IndirectControl


@dataclass
class Loading:
    """Load factors of the steps: ``steps`` equal increments to 1, or explicit ``factors``.

    With ``control`` (:class:`gimpx.IndirectControl`) the steps prescribe the controlled
    displacement measure instead (``steps`` equal increments to ``control.total``) and the load
    factor is solved for.

    Attributes:
        steps: the number of equal steps (when ``factors_`` is None).
        factors_: the path parameter at the end of each step, or None (TOML ``factors``).
        control: indirect displacement control, or None (load control).
    """

    steps: int = 1
    factors_: Sequence[float] | None = None
    control: IndirectControl | None = None

    def factors(self) -> npt.NDArray[np.float64]:
        """The path parameter at the end of each step.

        Returns:
            (n_steps,) load factors, or values of the controlled measure under control.
        """
        if self.factors_ is not None:
            return np.asarray(self.factors_, dtype=float)
        end = 1.0 if self.control is None else self.control.total
        return np.linspace(0.0, end, self.steps + 1)[1:]

    def check(self) -> None:
        """Raise GimpxError for a bad number of steps or bad factors (sizes checked first)."""
        if self.factors_ is None:
            try:
                as_int(self.steps, "loading steps", 1)
            except GimpxError:
                raise GimpxError(
                    f"loading steps must be a positive integer (got {self.steps!r})."
                ) from None
            check_run_size([1], self.steps, 0)  # before the factors are allocated
        elif isinstance(self.factors_, str) or np.ndim(self.factors_) != 1:
            raise GimpxError(f"loading factors must be a list of numbers (got {self.factors_!r}).")
        f = as_vector(self.factors(), "loading factors")
        if f.size == 0:
            raise GimpxError("loading factors must be a non-empty list of finite numbers.")


@dataclass
class OutputSettings:
    """Where and how often to write.

    Attributes:
        directory: the output directory (None: no files).
        every: write every this many steps (and the last).
        grid_fields: write the grid series (VTU) too.
        checkpoint: write a checkpoint with every written step (``gimpx run --resume``).
    """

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
