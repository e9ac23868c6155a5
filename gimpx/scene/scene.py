"""A scene: grid, points, material, effects, loading, solver and output settings (data).

Build it in Python (``Scene(grid=..., points=..., ...)``) or from a TOML file
(:meth:`Scene.from_toml`). :meth:`Scene.validate` checks everything before a run and returns
the prepared run (:class:`gimpx.scene.validate.PreparedScene`); the scene itself is never
changed, so one scene can be run again, or changed and run again. Only the effects a scene
lists are assembled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gimpx.errors import ConvergenceError, GimpxError
from gimpx.grid import BackgroundGrid
from gimpx.materials import Material
from gimpx.points import MaterialPoints
from gimpx.rundir import check_run_directory, check_run_size, prepare_run_directory, scene_size
from gimpx.scene.settings import Loading, OutputSettings
from gimpx.scene.toml import read_toml, scene_arguments
from gimpx.scene.validate import PreparedScene, choose_kinematics, prepare
from gimpx.solver import Solver, SolverSettings
from gimpx.terms import Term


@dataclass
class Scene:
    """Everything a run needs, as data.

    Attributes:
        grid: the background grid.
        points: the material points (their initial state).
        material: the constitutive model.
        effects: the terms the scene lists (loads, constraints, stabilisation, kinematics,
            regularisation); only these are assembled.
        scheme: "mpm", "ugimp" or "cpgimp".
        kinematics: "small", "hencky" (finite strain) or None (small, unless an effect such
            as ``finite_strain`` chooses).
        move_points: False keeps the points as fixed quadrature points (small strain).
        small_supports: what becomes of grid nodes that a point's domain reaches by a sliver
            (empty cells next to the material): "extend" (default) ties each node with a
            support below 0.01 h^d to its well-supported neighbours by Q1 extrapolation
            (:class:`gimpx.SmallSupportExtension`, unless an effect already stabilises small
            supports); "drop" leaves out nodes whose support is below 1e-8 of the largest and
            keeps the others as they are.
        loading: load factors or indirect control.
        solver: Newton and PETSc settings.
        output: where and how often to write.
        name: the scene's name (its file's stem for TOML scenes).
    """

    grid: BackgroundGrid
    points: MaterialPoints
    material: Material
    effects: list[Term] = field(default_factory=list)
    scheme: str = "ugimp"
    move_points: bool = True
    loading: Loading = field(default_factory=Loading)
    solver: SolverSettings = field(default_factory=SolverSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    name: str = "scene"
    kinematics: Any = None
    small_supports: str = "extend"

    def validate(self) -> PreparedScene:
        """Check every part of the scene; raise GimpxError naming the problem and the fix.

        Returns:
            The prepared run (:class:`gimpx.scene.validate.PreparedScene`); the scene is
            unchanged. In parallel the checks run collectively (every rank raises the same
            error) and the prepared points are those of the cells this rank owns.
        """
        return prepare(self)

    @property
    def finite_strain(self) -> bool:
        """True when the scene's kinematics is finite strain."""
        return bool(choose_kinematics(self).finite)

    def run(self, directory: str | Path | None = None, progress=None,
            overwrite: bool = False) -> Solver:
        """Validate, then run every load step, writing output when a directory is given.

        A directory that holds a run is refused (nothing touched) unless ``overwrite=True``
        (its gimpx output is then removed first); continue an interrupted run with
        :func:`gimpx.checkpoint.resume`.

        Args:
            directory: the output directory (overrides ``output.directory``), or None.
            progress: ``progress(record, n_steps)`` after each step, or None.
            overwrite: replace a run the directory holds.

        Returns:
            The :class:`gimpx.Solver` after the last step (its PETSc objects destroyed; they
            are made again if it is used further).
        """
        from gimpx.io import OutputWriter

        output = self.output if directory is None else OutputSettings(
            **{**self.output.__dict__, "directory": str(directory)})
        mode = "overwrite" if overwrite else "new"
        flags = {"overwrite": "overwrite=True", "out": "directory",
                 "resume": "gimpx.checkpoint.resume(scene, directory)"}
        if output.directory:
            check_run_directory(output.directory, mode, self.grid.comm, flags)
        run = self.validate()
        run.output = output
        writer = None
        if output.directory:
            prepare_run_directory(output.directory, mode, self.grid.comm, flags)
            writer = OutputWriter(run, checkpoint=output.checkpoint)
        solver = Solver(run, writer=writer, progress=progress)
        try:
            solver.run()
        except (GimpxError, ConvergenceError) as exc:
            if writer is not None:
                writer.close(solver, error=str(exc))
                writer = None
            raise
        finally:
            if writer is not None:
                writer.close(solver)
            solver.close()
        return solver

    @classmethod
    def from_toml(cls, path: str | Path) -> Scene:
        """The scene of a TOML file (its name is the file's stem).

        Args:
            path: the scene file.

        Returns:
            The :class:`Scene` (named after the file's stem).
        """
        scene = cls.from_dict(read_toml(path))
        scene.name = Path(path).stem
        return scene

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """The scene of a parsed TOML table (every key checked by name; a scene too large
        for the machine's memory is refused before anything is allocated).

        Args:
            data: a parsed TOML table of a scene.

        Returns:
            The :class:`Scene`.
        """
        size = scene_size(data) if isinstance(data, dict) else None
        if size is not None:
            check_run_size(*size)
        return cls(**scene_arguments(data))
