"""Runtime faults: a step that does not converge, a material that returns NaN, a linear solve
that fails, a particle that leaves the grid. Each is cut and/or reported with a message naming
the step, and the last converged state (in memory and on disk) is kept intact."""

from __future__ import annotations

import importlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import compressed_block_toml

import gimpx
from gimpx._dolfinx import PETSc
from gimpx.checkpoint import read_checkpoint
from gimpx.cli import main
from gimpx.io import read_vtp_arrays
from gimpx.materials import LinearElastic, MaterialResponse
from gimpx.problems import self_weight_column, softening_bar


@pytest.fixture(autouse=True)
def clean_petsc_options():
    """Remove the solver options a test put into PETSc's global database."""
    yield
    options = PETSc.Options()
    for key in list(options.getAll()):
        if key.startswith("gimpx_"):
            options.delValue(key)


def snapshot(points: gimpx.MaterialPoints) -> dict[str, np.ndarray]:
    arrays = {name: getattr(points, name).copy() for name in points.ARRAYS}
    arrays.update({f"state:{k}": v.copy() for k, v in points.state.items()})
    return arrays


def assert_unchanged(points: gimpx.MaterialPoints, before: dict[str, np.ndarray]) -> None:
    """Bit for bit: a failed attempt must not touch the committed state."""
    now = snapshot(points)
    assert sorted(now) == sorted(before)
    for name, value in before.items():
        np.testing.assert_array_equal(now[name], value, err_msg=name)


def track_commits(solver: gimpx.Solver) -> list[tuple[float, dict]]:
    """Record (path, points) after every converged (sub-)step of ``solver``."""
    commits: list[tuple[float, dict]] = []
    load_step = solver._load_step

    def tracked(path_n, path, step, **options):
        result = load_step(path_n, path, step, **options)
        commits.append((solver.path, snapshot(solver.points)))
        return result

    solver._load_step = tracked
    return commits


def all_finite(points: gimpx.MaterialPoints) -> bool:
    arrays = [getattr(points, n) for n in points.ARRAYS] + list(points.state.values())
    return all(np.all(np.isfinite(a)) for a in arrays)


# -- (a) a step that does not converge -------------------------------------------------------------
def test_nonconvergence_names_step_cuts_and_load_factor_and_keeps_state():
    scene = softening_bar(10, steps=12)  # first plastic step: 9
    scene.solver.max_iterations = 1  # enough for an elastic step, never for a plastic one
    scene.solver.max_cuts = 2
    solver = gimpx.Solver(scene.validate())
    commits = track_commits(solver)
    with pytest.raises(gimpx.ConvergenceError) as err:
        solver.run()
    message = str(err.value)
    assert "load step 9 (load factor 0.666667 -> 0.75)" in message
    assert "after 2 cuts" in message and "Newton reached 1 iterations" in message
    # the cuts converged up to the yield point; that state is the one kept and named
    assert 2.0 / 3.0 < solver.path < 0.75
    assert f"last converged state (load factor {solver.path:g}" in message
    assert solver.step_index == 8 and len(solver.history) == 8
    assert commits[-1][0] == solver.path
    assert_unchanged(solver.points, commits[-1][1])
    assert np.all(solver.points.state["eq_plastic_strain"] == 0.0)


def test_a_failure_in_the_plastic_range_keeps_the_last_converged_substep():
    scene = softening_bar(10, steps=12)
    solver = gimpx.Solver(scene.validate())
    factors = scene.loading.factors()
    for step in range(1, 10):  # through the first plastic step
        solver.advance(factors[step - 1], step)
    assert solver.points.state["eq_plastic_strain"].max() > 0.0
    before = (solver.path, snapshot(solver.points))
    commits = track_commits(solver)
    solver.settings.max_iterations = 1
    solver.settings.max_cuts = 3
    with pytest.raises(gimpx.ConvergenceError, match=r"load step 10 .* after 3 cuts"):
        solver.advance(factors[9], 10)
    path, kept = commits[-1] if commits else before
    assert solver.path == path and factors[8] <= path < factors[9]
    assert solver.step_index == 9 and len(solver.history) == 9
    assert_unchanged(solver.points, kept)


class StiffTangent(LinearElastic):
    """Linear elasticity whose tangent is five times too stiff: each Newton correction is a
    fifth of the one needed, so the residual falls by 0.8 per iteration (relative to a force
    scale that grows with the internal force: by a little more at first)."""

    linear = False

    def update_elastic(self, strain, state, dim):
        r = super().update_elastic(strain, state, dim)
        return MaterialResponse(r.stress, 5.0 * r.tangent, r.state)


def stiff_tangent_run(**settings) -> list:
    """The relative residuals of a stiff-tangent column's one attempt (max_cuts 0), and the
    error (None when it converged)."""
    scene = self_weight_column(2, 6, steps=1)
    scene.material = StiffTangent(1e6, 0.0)
    scene.solver.max_cuts = 0
    for key, value in settings.items():
        setattr(scene.solver, key, value)
    solver = gimpx.Solver(scene.validate())
    seen: list = []
    newton_module = importlib.import_module("gimpx.solver.newton")
    original = newton_module.stagnated

    def watching(residuals, *args, **kwargs):
        seen[:] = list(residuals)
        return original(residuals, *args, **kwargs)

    newton_module.stagnated = watching
    try:
        solver.run()
        error = None
    except gimpx.ConvergenceError as exc:
        error = exc
    finally:
        newton_module.stagnated = original
        solver.close()
    return seen, error


def test_a_stagnating_newton_is_given_up_after_the_stagnation_window():
    # about 0.8 per iteration: 8 iterations gain 0.8^8 = 0.17, less than the tenth asked for,
    # so the attempt ends at the first iteration k whose residual is above a tenth of that
    # of iteration k - 8 (the residuals fall monotonically), well before max_iterations
    seen, error = stiff_tangent_run(stagnation=8)
    rates = np.array(seen[1:]) / np.array(seen[:-1])
    assert np.all(rates < 0.8 + 1e-9) and rates[-1] > 0.77
    k = next(k for k in range(8, len(seen)) if seen[k] > 0.1 * seen[k - 8])
    assert len(seen) == k + 1 < 26
    # (under load control a stagnating Newton at every attempt reads as a lost equilibrium)
    assert error is not None and error.kind == "collapse"
    assert f"Newton stagnated: after {k} iterations" in str(error)
    assert "solver stagnation = 8" in str(error) and "after 0 cuts" in str(error)
    # 0.8^12 = 0.069 gains the tenth: a window of 12 lets it run on to max_iterations
    seen, error = stiff_tangent_run(stagnation=12, max_iterations=20)
    assert "Newton reached 20 iterations" in str(error) and len(seen) == 21
    # without the test (the default) it converges, slowly: 0.8^n < rtol 1e-9 at n = 93
    seen, error = stiff_tangent_run(max_iterations=120)
    assert error is None


def test_solver_stagnation_must_be_a_whole_number_of_at_least_zero():
    scene = self_weight_column(2, 6, steps=1)
    scene.solver.stagnation = -1
    with pytest.raises(gimpx.GimpxError, match="solver stagnation must be >= 0"):
        scene.validate()


# -- (b) a material that returns NaN ---------------------------------------------------------------
class NaNAbove(LinearElastic):
    """Linear elasticity that returns NaN (in ``what``) once a strain exceeds ``limit``."""

    linear = False

    def __init__(self, E: float, limit: float, what: str = "stress") -> None:
        super().__init__(E, 0.0)
        self.limit, self.what = limit, what

    def initial_state(self, n):
        return {"damage": np.zeros(n)}

    def update_elastic(self, strain, state, dim):
        r = super().update_elastic(strain, state, dim)
        stress, tangent = r.stress.copy(), np.broadcast_to(r.tangent, (strain.shape[0],
                                                                        *r.tangent.shape[1:]))
        tangent = tangent.copy()
        damage = np.zeros(strain.shape[0])
        bad = np.abs(strain).max(axis=(1, 2)) > self.limit
        if self.what == "stress":
            stress[bad] = np.nan
        elif self.what == "tangent":
            tangent[bad] = np.nan
        else:
            damage[bad] = np.nan
        return MaterialResponse(stress, tangent, {"damage": damage})


# the column's largest strain is rho g H / E = 8e-3 at load factor 1: NaN beyond load 0.6
LIMIT = 0.6 * 80.0 * 10.0 * 10.0 / 1e6


@pytest.mark.parametrize("what", ["stress", "tangent"])
def test_nan_material_is_cut_then_reported_and_never_written(tmp_path, what):
    scene = self_weight_column(2, 6, steps=4)
    scene.material = NaNAbove(1e6, LIMIT, what)
    scene.solver.max_cuts = 3
    out = tmp_path / "run"
    with pytest.raises(gimpx.ConvergenceError) as err:
        scene.run(directory=out)
    message = str(err.value)
    # the trial stress (or tangent) of step 3 is NaN: the material update is refused at once,
    # the step is cut down to the limit, then reported
    failed, reason = 3, "the material update returned NaN or Inf"
    assert "load step 3 (load factor 0.5 -> 0.75)" in message
    assert "after 3 cuts" in message and reason in message
    points = scene.points  # the solver works on the scene's points
    assert all_finite(points)
    if what == "stress":
        assert np.abs(points.strain).max() <= LIMIT
    # on disk: the converged steps only, all finite; the summary says failed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert [s["step"] for s in summary["steps"]] == list(range(1, failed))
    for vtp in sorted((out / "particles").glob("*.vtp")):
        for name, values in read_vtp_arrays(vtp).items():
            assert np.all(np.isfinite(values)), (vtp.name, name)
    assert read_checkpoint(out).step_index == failed - 1


def test_nan_in_the_material_state_is_never_committed():
    scene = self_weight_column(2, 6, steps=4)
    scene.material = NaNAbove(1e6, LIMIT, "state")
    with pytest.raises(gimpx.ConvergenceError, match="NaN or Inf"):
        scene.run()
    assert all_finite(scene.points)


# -- (c) a linear solve that fails -----------------------------------------------------------------
def test_failed_linear_solve_is_cut_and_reported():
    scene = self_weight_column(2, 6, steps=2)
    # one unpreconditioned CG iteration cannot reach rtol 1e-14: KSP_DIVERGED_MAX_IT (-3)
    scene.solver.petsc_options = {"ksp_type": "cg", "pc_type": "none", "ksp_max_it": 1,
                                  "ksp_rtol": 1e-14}
    scene.solver.max_cuts = 2
    solver = gimpx.Solver(scene.validate())
    before = snapshot(solver.points)
    with pytest.raises(gimpx.ConvergenceError) as err:
        solver.run()
    message = str(err.value)
    assert "load step 1 (load factor 0 -> 0.5)" in message and "after 2 cuts" in message
    assert "the linear solver failed (PETSc KSP reason -3)" in message
    assert solver._ksp.getConvergedReason() == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT
    assert solver.step_index == 0 and solver.path == 0.0
    assert_unchanged(solver.points, before)


def test_solver_options_do_not_leak_into_the_next_scene():
    failing = self_weight_column(2, 6, steps=1)
    failing.solver.petsc_options = {"ksp_type": "cg", "pc_type": "none", "ksp_max_it": 1,
                                    "ksp_rtol": 1e-14}
    gimpx.Solver(failing.validate())
    scene = self_weight_column(2, 6, steps=1)
    scene.solver.petsc_options = {"ksp_type": "cg", "pc_type": "jacobi"}
    scene.run()  # CG with its default tolerances converges on this SPD system


# -- (d) the output of a failing CLI run ----------------------------------------------------------
BLOCK = compressed_block_toml((2, 3), 0.0024, 6,
                              "\n[solver]\nmax_iterations = MAXIT\nmax_cuts = 1\n")


def test_failing_cli_run_keeps_every_converged_step_readable(tmp_path, capsys):
    toml = tmp_path / "block.toml"
    toml.write_text(BLOCK.replace("MAXIT", "1"))
    out = tmp_path / "out"
    assert main(["run", str(toml), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "gimpx: error: load step 3 (load factor 0.333333 -> 0.5) did not converge" in err
    assert "Traceback" not in err

    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert [s["step"] for s in summary["steps"]] == [1, 2]
    listed = [d.get("file") for d in ET.parse(out / "particles.pvd").getroot().iter("DataSet")]
    assert listed == ["particles/step_00001.vtp", "particles/step_00002.vtp"]
    assert sorted(p.name for p in (out / "particles").iterdir()) == [Path(f).name for f in listed]
    for f in listed:
        arrays = read_vtp_arrays(out / f)
        assert arrays["stress"].shape == (16, 9)
        assert all(np.all(np.isfinite(v)) for v in arrays.values())
    assert read_checkpoint(out).step_index == 2

    # with workable settings the run continues from step 2 and ends where a fresh run does
    toml.write_text(BLOCK.replace("MAXIT", "25"))
    assert main(["run", str(toml), "--out", str(out), "--resume"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and len(summary["steps"]) == 6
    reference = gimpx.Scene.from_toml(toml).run()
    assert reference.points.state["eq_plastic_strain"].max() > 0.0
    final = read_vtp_arrays(out / "particles" / "step_00006.vtp")
    np.testing.assert_allclose(final["stress"], reference.points.stress.reshape(-1, 9),
                               rtol=0, atol=1e-12 * np.abs(reference.points.stress).max())


# -- (e) a particle that leaves the grid ----------------------------------------------------------
def test_particle_leaving_the_grid_names_step_and_count_and_keeps_state():
    # no headroom: the grid ends at the top of the column, which is pulled up by 2 m in 4 steps
    scene = self_weight_column(2, 4, steps=4, headroom=0)
    scene.effects.append(gimpx.Dirichlet(1, 10.0, "displacement", components=[1], value=2.0))
    solver = gimpx.Solver(scene.validate())
    commits = track_commits(solver)
    with pytest.raises(gimpx.GimpxError) as err:
        solver.run()
    message = str(err.value)
    # u = y/10 at load factor 0.5: the top row (centres at 9.375 m, 2 points) leaves
    assert "2 material point(s)" in message and "at load step 2" in message
    assert "outside the background grid" in message and "extend the grid" in message
    assert solver.step_index == 1 and len(commits) == 1
    assert_unchanged(solver.points, commits[0][1])
    assert np.all(solver.points.x[:, 1] <= 10.0)


def test_solver_stagnation_is_read_from_toml(tmp_path):
    """``[solver] stagnation`` reaches the solver settings (0, off, without it)."""
    base = (Path(__file__).resolve().parents[1] / "demos" / "scenes" / "column_2d.toml").read_text()
    toml = tmp_path / "scene.toml"
    toml.write_text(base)
    assert gimpx.Scene.from_toml(toml).solver.stagnation == 0
    toml.write_text(base + "\n[solver]\nstagnation = 8\n")
    assert gimpx.Scene.from_toml(toml).solver.stagnation == 8
