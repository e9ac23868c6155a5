"""The factor of safety by strength reduction (Zienkiewicz, Humpheson & Lewis 1975; Griffiths
& Lane 1999, Geotechnique 49(3) 387-403).

The scene is run with every material's strength divided by a trial factor F,

    c_F = c / F,   tan(phi_F) = tan(phi) / F,   tan(psi_F) = tan(psi) / F   (Mohr-Coulomb,
    Drucker-Prager),      sigma_y,F = sigma_y / F  (von Mises: c_u / F),

(per-point strengths ``cohesion0``/``sigma_y0`` in the state, residual strengths and hardening
moduli likewise; elastic materials unchanged) under its own loading (its gravity). A trial
fails when a load step does not converge (the solver's cuts run out), or, with ``runaway``,
when the displacement of the control point exceeds ``runaway`` times its value at the
smallest trial F. F is bracketed (the stable ``lower``, then 1.5 times larger until a trial
fails) and bisected until the bracket is narrower than ``tolerance`` F; the factor of safety
is the largest stable F found. The mechanism is the displacement of the stable trial at F
less that of the first stable trial (its elastic part, mostly): the plastic flow that
collapses the scene just above F.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.errors import ConvergenceError, GimpxError, as_float
from gimpx.materials import DruckerPrager, LinearElastic, MohrCoulomb, VonMises
from gimpx.materials.dispatch import MaterialSet, as_material
from gimpx.points import MaterialPoints

#: per-point strengths in the state that strength reduction divides by F
STRENGTH_STATE = ("cohesion0", "sigma_y0")


def reduce_strength(material: Any, F: float) -> Any:
    """The material with its strength divided by F (see the module docstring).

    Args:
        material: a material or a :class:`gimpx.MaterialSet`.
        F: the strength reduction factor (> 0).

    Returns:
        A new material (or set) of the same type; elastic materials are returned as they are.

    Raises:
        GimpxError: a material whose strength gimpx does not know how to reduce.
    """
    material = as_material(material)
    if isinstance(material, MaterialSet):
        return MaterialSet({k: reduce_strength(m, F) for k, m in material.materials.items()})
    if isinstance(material, LinearElastic):
        return material
    params = _constructor_arguments(material)
    if isinstance(material, MohrCoulomb | DruckerPrager):
        params["cohesion"] = material.cohesion / F
        params["friction_angle"] = _reduced_angle(material.friction_angle, F)
        if params.get("dilation_angle") is not None:
            params["dilation_angle"] = _reduced_angle(params["dilation_angle"], F)
        params["residual_cohesion"] = material.residual_cohesion / F
        params["hardening"] = material.hardening / F
    elif isinstance(material, VonMises):
        params["sigma_y"] = material.sigma_y / F
        params["residual_yield"] = material.residual_yield / F
        params["hardening"] = material.hardening / F
    else:
        raise GimpxError(f"strength reduction knows Mohr-Coulomb, Drucker-Prager, von Mises "
                         f"and elastic materials; {type(material).__name__} has no strength "
                         "it can divide by F.")
    reduced = type(material)(**params)
    for key, value in vars(material).items():  # e.g. compiled = False
        if key not in params and not key.startswith("_") and not hasattr(reduced, key):
            setattr(reduced, key, value)
    return reduced


def _reduced_angle(degrees: float, F: float) -> float:
    return float(np.degrees(np.arctan(np.tan(np.radians(degrees)) / F)))


def _constructor_arguments(material: Any) -> dict[str, Any]:
    names = [p for p in inspect.signature(type(material).__init__).parameters if p != "self"]
    return {k: getattr(material, k) for k in names if hasattr(material, k)}


@dataclass
class Trial:
    """One run of the scene with the strength divided by ``F``.

    Attributes:
        F: the reduction factor.
        stable: whether every load step converged (and the control point did not run away).
        reason: why it failed (None when stable).
        control_displacement: |u| of the control point at the last converged step.
        steps: load steps completed.
        iterations: Newton iterations, all steps.
        wall_time: seconds.
    """

    F: float
    stable: bool
    reason: str | None
    control_displacement: float
    steps: int
    iterations: int
    wall_time: float


@dataclass
class SafetyResult:
    """What :func:`factor_of_safety` returns.

    Attributes:
        factor: the factor of safety (the largest stable trial F).
        failed_at: the smallest failed trial F (the bracket's upper end).
        trials: every trial, in the order run.
        control: the reference position of the control point (d,).
        stable_points: the points of the stable trial at ``factor``.
        failed_points: the last converged points of the trial at ``failed_at``.
        first_points: the points of the first stable trial.
        stable_displacement: the displacement (N, d) of the stable trial at ``factor`` (the
            grid's, interpolated, when the points are fixed).
        first_displacement: that of the first stable trial (N, d).
        settings: the arguments of the study.
    """

    factor: float
    failed_at: float
    trials: list[Trial]
    control: npt.NDArray[np.float64]
    stable_points: MaterialPoints
    failed_points: MaterialPoints
    first_points: MaterialPoints
    stable_displacement: npt.NDArray[np.float64]
    first_displacement: npt.NDArray[np.float64]
    settings: dict[str, Any] = field(default_factory=dict)

    def mechanism(self) -> npt.NDArray[np.float64]:
        """The failure mechanism (N, d), in the order of ``stable_points``: its displacement
        less that of the first stable trial (by point id)."""
        a, b = self.stable_points, self.first_points
        order_a, order_b = np.argsort(a.ids), np.argsort(b.ids)
        out = np.zeros_like(self.stable_displacement)
        out[order_a] = self.stable_displacement[order_a] - self.first_displacement[order_b]
        return out

    def to_dict(self) -> dict[str, Any]:
        """The result as plain JSON values."""
        return {"factor_of_safety": self.factor, "failed_at": self.failed_at,
                "control_point": self.control.tolist(), "settings": self.settings,
                "trials": [dataclasses.asdict(t) for t in self.trials]}


def _control_index(points: MaterialPoints, control) -> int:
    x0 = points.x0
    target = np.asarray(control, dtype=float)
    if target.shape != (points.dim,):
        raise GimpxError(f"the control point needs {points.dim} coordinates "
                         f"(got {target.tolist()}).")
    return int(np.argmin(np.sum((x0 - target) ** 2, axis=1)))


def run_reduced(scene, F: float, control: int | None = None
                ) -> tuple[Trial, MaterialPoints, npt.NDArray[np.float64]]:
    """Run ``scene`` once with its strength divided by F (the scene is not changed).

    Args:
        scene: a :class:`gimpx.Scene`.
        F: the reduction factor.
        control: the index of the control point (None: the largest displacement).

    Returns:
        The :class:`Trial`, the last converged points and their displacement (N, d): the
        points' own (x - X) when they move, else the grid displacement interpolated at the
        fixed points (the sum of the steps' increments).
    """
    from gimpx.solver import Solver
    from gimpx.stencil import build_stencil

    points = scene.points.copy()
    for key in STRENGTH_STATE:
        if key in points.state:
            points.state[key] = points.state[key] / F
    trial_scene = dataclasses.replace(scene, points=points,
                                      material=reduce_strength(scene.material, F),
                                      effects=[copy.copy(e) for e in scene.effects])
    trial_scene.output = dataclasses.replace(scene.output, directory=None)
    t0 = time.perf_counter()
    fixed = np.zeros_like(points.x)
    stencil = None if scene.move_points else build_stencil(scene.grid, points, scene.scheme)

    def accumulate(record, n_steps) -> None:  # fixed points: add the step's grid increment
        if stencil is not None:
            du = solver.step_increment.x.array.reshape(-1, scene.grid.dim)
            fixed[:] += stencil.interpolate(du)

    solver = Solver(trial_scene, progress=accumulate)
    reason = None
    try:
        solver.run()
    except ConvergenceError as exc:
        reason = str(getattr(exc, "cause", None) or exc)
    finally:
        solver.close()
    p = solver.points
    displacement = p.displacement if stencil is None else fixed
    u = np.linalg.norm(displacement, axis=1)
    k = int(np.argmax(u)) if control is None else control
    trial = Trial(float(F), reason is None, reason, float(u[k]), len(solver.history),
                  int(sum(r.iterations for r in solver.history)), time.perf_counter() - t0)
    return trial, p, displacement


def factor_of_safety(scene, lower: float = 1.0, upper: float | None = None,
                     tolerance: float = 0.01, control=None, runaway: float | None = None,
                     max_trials: int = 40,
                     progress: Callable[[Trial], None] | None = None) -> SafetyResult:
    """The factor of safety of ``scene`` by strength reduction (see the module docstring).

    Args:
        scene: a :class:`gimpx.Scene` whose loading brings its load (its gravity) on; it is
            not changed.
        lower: the first trial F (halved until a trial is stable).
        upper: a trial F expected to fail (None: 1.5 times the largest stable one, repeated).
        tolerance: stop when (F_failed - F_stable) <= tolerance F_stable.
        control: the reference position (d,) of the control point (None: the point that moves
            most in the first stable trial).
        runaway: a trial also fails when the control point moves more than this many times
            its displacement in the first stable trial (None: non-convergence only).
        max_trials: the largest number of trials.
        progress: called with every :class:`Trial`.

    Returns:
        A :class:`SafetyResult`.

    Raises:
        GimpxError: bad settings, no stable trial down to F = lower / 64, or no failure up to
            F = 1000 lower, or more than ``max_trials`` trials.
    """
    lower = as_float(lower, "the lower reduction factor")
    tolerance = as_float(tolerance, "the tolerance of F")
    if not lower > 0 or not 0 < tolerance < 1:
        raise GimpxError(f"strength reduction needs lower > 0 and 0 < tolerance < 1 (got "
                         f"lower = {lower}, tolerance = {tolerance}).")
    if upper is not None and not as_float(upper, "the upper reduction factor") > lower:
        raise GimpxError(f"the upper reduction factor must exceed the lower ({upper} <= "
                         f"{lower}).")
    if runaway is not None and not as_float(runaway, "runaway") > 1.0:
        raise GimpxError(f"runaway must be a ratio > 1 (got {runaway}).")
    scene.validate()  # bad input is reported before any trial
    trials: list[Trial] = []
    index = None if control is None else _control_index(scene.points, control)
    reference = None
    first = None

    def attempt(F: float) -> tuple[Trial, MaterialPoints]:
        nonlocal index, reference, first
        if len(trials) >= max_trials:
            raise GimpxError(f"strength reduction did not close the bracket in {max_trials} "
                             "trials: loosen the tolerance or give max_trials.")
        trial, p, u = run_reduced(scene, F, index)
        points = (p, u)
        if index is None and trial.stable:
            index = int(np.argmax(np.linalg.norm(u, axis=1)))
        if trial.stable and reference is None:
            reference, first = trial.control_displacement, points
        elif (trial.stable and runaway is not None
              and trial.control_displacement > runaway * reference):
            trial.stable = False
            trial.reason = (f"the control point moved {trial.control_displacement:.3g}, more "
                            f"than {runaway:g} times its {reference:.3g} at the first stable "
                            "trial")
        trials.append(trial)
        if progress is not None:
            progress(trial)
        return trial, points

    F_failed, failed = None, None
    F = lower
    trial, points = attempt(F)
    while not trial.stable:
        if F < lower / 64:
            raise GimpxError(f"the scene does not stand even with its strength divided by "
                             f"{F:g} (the first trial failed: {trial.reason}).")
        F_failed, failed = F, points
        F *= 0.5
        trial, points = attempt(F)
    F_stable, stable = F, points
    if F_failed is None:
        F = upper if upper is not None else 1.5 * F_stable
        while True:
            trial, points = attempt(F)
            if not trial.stable:
                F_failed, failed = F, points
                break
            F_stable, stable = F, points
            if F > 1000 * lower:
                raise GimpxError(f"the scene stands with its strength divided by {F:g}: it "
                                 "has no strength-governed failure under its loading.")
            F *= 1.5
    while F_failed - F_stable > tolerance * F_stable:
        F = 0.5 * (F_stable + F_failed)
        trial, points = attempt(F)
        if trial.stable:
            F_stable, stable = F, points
        else:
            F_failed, failed = F, points
    control_x = scene.points.x0[index] if index is not None else np.zeros(scene.points.dim)
    settings = {"lower": lower, "upper": upper, "tolerance": tolerance, "runaway": runaway}
    return SafetyResult(F_stable, F_failed, trials, np.asarray(control_x, dtype=float),
                        stable[0], failed[0], first[0], stable[1], first[1], settings)


def mechanism_picture(result: SafetyResult, path: str | Path, title: str = "") -> Path:
    """A picture of the mechanism: the points coloured by the magnitude of
    :meth:`SafetyResult.mechanism`, with its arrows, beside the equivalent plastic strain of
    the stable trial nearest to F.

    Args:
        result: what :func:`factor_of_safety` returned.
        path: the PNG to write.
        title: the picture's title (the factor of safety is added).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = result.stable_points
    order = np.argsort(p.ids)
    x = p.x0[order]
    m = result.mechanism()[order]  # mechanism() is in the order of stable_points
    mag = np.linalg.norm(m, axis=1)
    eq = p.state.get("eq_plastic_strain", np.zeros(p.count))[order]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
    size = max(4.0, 4000.0 / max(p.count, 1))
    a = axes[0].scatter(x[:, 0], x[:, 1], c=mag, s=size, cmap="viridis", marker="s")
    step = max(1, p.count // 400)
    if mag.max(initial=0.0) > 0.0:
        axes[0].quiver(x[::step, 0], x[::step, 1], m[::step, 0], m[::step, 1], color="w",
                       width=0.002)
    first = result.trials[0].F if result.trials[0].stable else min(
        t.F for t in result.trials if t.stable)
    axes[0].set_title(f"mechanism |u(F={result.factor:.3f}) - u(F={first:.3f})|")
    fig.colorbar(a, ax=axes[0])
    b = axes[1].scatter(x[:, 0], x[:, 1], c=eq, s=size, cmap="magma", marker="s")
    axes[1].set_title(f"equivalent plastic strain at F = {result.factor:.3f}")
    fig.colorbar(b, ax=axes[1])
    for ax in axes:
        ax.set_aspect("equal")
    fig.suptitle(f"{title} factor of safety F = {result.factor:.3f} "
                 f"(fails at {result.failed_at:.3f})".strip())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_safety(result: SafetyResult, directory: str | Path, name: str = "safety",
                 picture: bool = True) -> dict[str, Path]:
    """Write ``DIR/NAME.json`` (the factor, the bracket, every trial) and the mechanism
    picture ``DIR/NAME_mechanism.png``.

    Args:
        result: what :func:`factor_of_safety` returned.
        directory: the output directory.
        name: the files' stem.
        picture: write the picture too.

    Returns:
        {"json": path, "picture": path (when written)}.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    out = {"json": directory / f"{name}.json"}
    out["json"].write_text(json.dumps(result.to_dict(), indent=1) + "\n")
    if picture:
        out["picture"] = mechanism_picture(result, directory / f"{name}_mechanism.png")
    return out
