"""Checkpoint and restart: a resumed run ends where an uninterrupted one does (to 1e-12),
also after a real SIGKILL of `gimpx run`, and a damaged or foreign checkpoint is refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import compressed_block_toml

import gimpx
import gimpx.files
from gimpx.checkpoint import read_checkpoint, resume, write_checkpoint
from gimpx.io import OutputWriter, point_arrays, read_vtp_arrays
from gimpx.problems import self_weight_column, softening_bar

REPO = Path(__file__).resolve().parents[1]
TOL = 1e-12


class Stop(Exception):
    """Raised from a progress callback to interrupt a run after a chosen step."""


def stop_after(k: int):
    def progress(record, n_steps):
        if record.step == k:
            raise Stop

    return progress


def assert_same_points(a: gimpx.MaterialPoints, b: gimpx.MaterialPoints, tol: float = TOL):
    """Every particle array and state array equal to tol relative to its magnitude."""
    for name in gimpx.MaterialPoints.ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        scale = max(1.0, float(np.max(np.abs(y), initial=0.0)))
        assert np.max(np.abs(x - y), initial=0.0) <= tol * scale, name
    assert sorted(a.state) == sorted(b.state)
    for name in a.state:
        scale = max(1.0, float(np.max(np.abs(b.state[name]), initial=0.0)))
        assert np.max(np.abs(a.state[name] - b.state[name]), initial=0.0) <= tol * scale, name


def column():
    return self_weight_column(2, 6, steps=5)


def plastic_bar():
    # von Mises with linear softening, no regularisation: plastic state from step 9 on
    return softening_bar(10, steps=12)


def test_resumed_column_equals_uninterrupted_run(tmp_path):
    reference = column().run()
    out = tmp_path / "run"
    with pytest.raises(Stop):
        column().run(directory=out, progress=stop_after(2))
    saved = read_checkpoint(out)
    assert saved.step_index == 2 and len(saved.history) == 2 and len(saved.pvd_entries) == 2

    scene = column()
    scene.output.directory = str(out)
    writer = OutputWriter(scene)
    solver = resume(scene, out, writer=writer)
    assert solver.step_index == 2 and solver.load_factor == pytest.approx(0.4, abs=1e-15)
    solver.run()
    writer.close(solver)
    assert_same_points(solver.points, reference.points)
    assert [r.step for r in solver.history] == [1, 2, 3, 4, 5]
    for mine, theirs in zip(solver.history, reference.history, strict=True):
        assert mine.load_factor == theirs.load_factor and mine.iterations == theirs.iterations

    # the output continues: one PVD series, one summary, every step readable
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["resumed_from_steps"] == [2]
    assert [s["step"] for s in summary["steps"]] == [1, 2, 3, 4, 5]
    files = [d.get("file") for d in ET.parse(out / "particles.pvd").getroot().iter("DataSet")]
    assert files == [f"particles/step_{k:05d}.vtp" for k in range(1, 6)]
    last = read_vtp_arrays(out / files[-1])
    np.testing.assert_allclose(last["stress"], point_arrays(reference.points)["stress"],
                               rtol=0, atol=TOL * np.abs(reference.points.stress).max())
    grid = [d.get("file") for d in ET.parse(out / "grid.pvd").getroot().iter("DataSet")]
    assert grid == [f"grid/step_{k:05d}.vtu" for k in range(1, 6)]
    assert read_checkpoint(out).step_index == 5
    assert sorted(p.name for p in (out / "checkpoint").iterdir()) == [
        "checkpoint.json", "points_00005.npz"]


@pytest.mark.parametrize("k", [4, 10])  # elastic so far / past the onset of softening
def test_resumed_plastic_bar_equals_uninterrupted_run(tmp_path, k):
    reference = plastic_bar().run()
    assert reference.points.state["eq_plastic_strain"].max() > 1e-4  # internal state matters

    scene = plastic_bar().validate()
    solver = gimpx.Solver(scene)
    for step, target in enumerate(scene.loading.factors()[:k], start=1):
        solver.advance(target, step)
    write_checkpoint(tmp_path, solver)  # no writer: a checkpoint of the bare solver
    if k == 10:
        assert read_checkpoint(tmp_path).state["eq_plastic_strain"].max() > 0.0

    resumed = resume(plastic_bar(), tmp_path)
    assert resumed.step_index == k
    resumed.run()
    assert_same_points(resumed.points, reference.points)
    assert [r.iterations for r in resumed.history] == [r.iterations for r in reference.history]


def test_a_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    scene = column().validate()
    solver = gimpx.Solver(scene)
    solver.advance(0.2, 1)
    write_checkpoint(tmp_path, solver)
    x_step1 = solver.points.x.copy()
    solver.advance(0.4, 2)

    real_replace = os.replace

    def killed_before_commit(src, dst):
        if Path(dst).name == "checkpoint.json":
            raise KeyboardInterrupt  # the process dies before the index names step 2
        real_replace(src, dst)

    monkeypatch.setattr(gimpx.files.os, "replace", killed_before_commit)
    with pytest.raises(KeyboardInterrupt):
        write_checkpoint(tmp_path, solver)
    monkeypatch.undo()
    saved = read_checkpoint(tmp_path)
    assert saved.step_index == 1
    np.testing.assert_array_equal(saved.arrays["x"], x_step1)
    # the next complete write commits step 2 and removes the stale files
    write_checkpoint(tmp_path, solver)
    assert read_checkpoint(tmp_path).step_index == 2
    assert sorted(p.name for p in (tmp_path / "checkpoint").iterdir()) == [
        "checkpoint.json", "points_00002.npz"]


def test_missing_damaged_and_foreign_checkpoints_are_refused(tmp_path):
    with pytest.raises(gimpx.GimpxError, match="no checkpoint in"):
        read_checkpoint(tmp_path)
    scene = column().validate()
    solver = gimpx.Solver(scene)
    solver.advance(0.2, 1)
    write_checkpoint(tmp_path, solver)

    with pytest.raises(gimpx.GimpxError, match="grid"):
        resume(self_weight_column(2, 8, steps=5), tmp_path)
    with pytest.raises(gimpx.GimpxError, match="other load factors"):
        resume(self_weight_column(2, 6, steps=3), tmp_path)  # like a changed --steps
    other = column()
    other.material = gimpx.VonMises(1e6, 0.0, 1e9)
    with pytest.raises(gimpx.GimpxError, match="material.type 'LinearElastic' -> 'VonMises'"):
        resume(other, tmp_path)
    extended = self_weight_column(2, 6, steps=5)
    extended.loading.factors_ = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]  # more steps after the same ones
    assert resume(extended, tmp_path).step_index == 1

    npz = next((tmp_path / "checkpoint").glob("points_*.npz"))
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(gimpx.GimpxError, match="damaged"):
        read_checkpoint(tmp_path)
    (tmp_path / "checkpoint" / "checkpoint.json").write_text("{not json")
    with pytest.raises(gimpx.GimpxError, match="cannot be read"):
        read_checkpoint(tmp_path)


def test_cli_resume_without_checkpoint_fails_cleanly(tmp_path, capsys):
    from gimpx.cli import main

    scene = REPO / "demos" / "scenes" / "column_2d.toml"
    assert main(["run", str(scene), "--out", str(tmp_path / "new"), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "gimpx: error: no checkpoint in" in err and "Traceback" not in err
    # a completed run resumes to nothing and stays completed
    out = tmp_path / "done"
    assert main(["run", str(scene), "--out", str(out)]) == 0
    assert main(["run", str(scene), "--out", str(out), "--resume"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and len(summary["steps"]) == 2


def _platen(lam):
    return -0.01 * lam


def _faster_platen(lam):
    return -0.02 * lam


def test_a_changed_python_scene_is_refused_naming_each_change(tmp_path):
    from gimpx.checkpoint import describe_scene

    scene = column().validate()
    solver = gimpx.Solver(scene)
    solver.advance(0.2, 1)
    write_checkpoint(tmp_path, solver)

    heavier = self_weight_column(2, 6, steps=5, g=20.0, density=100.0)
    with pytest.raises(gimpx.GimpxError) as refused:
        resume(heavier, tmp_path)
    # total mass: density x the column's area, one cell (10/6 m) wide and 10 m tall
    assert str(refused.value) == (
        "the scene changed since the checkpoint: effects[0].g [0.0, -10.0] -> [0.0, -20.0], "
        "points.mass (total mass) 1333.33 -> 1666.67; rerun without --resume (add --overwrite to "
        "replace the old run)")

    # a callable parameter is described by its qualified name
    moving = column()
    moving.effects.append(gimpx.Dirichlet(1, 10.0, "displacement", components=[1],
                                          value=_platen))
    description = describe_scene(moving)
    assert description["effects[4].value"] == f"callable {__name__}._platen"
    moving.effects[4].value = _faster_platen
    assert describe_scene(moving)["effects[4].value"] == f"callable {__name__}._faster_platen"


# -- a changed scene ------------------------------------------------------------------------------
CHANGED_STEPS = 4


@pytest.fixture(scope="module")
def interrupted_block(tmp_path_factory) -> tuple[Path, str]:
    """The compressed block (4 load steps, given as factors) interrupted after step 2: its
    output directory and its TOML text."""
    folder = tmp_path_factory.mktemp("changed")
    text = compressed_block_toml((2, 3), 0.05, CHANGED_STEPS).replace(
        f"steps = {CHANGED_STEPS}", "factors = [0.25, 0.5, 0.75, 1.0]")
    toml = folder / "block.toml"
    toml.write_text(text)
    with pytest.raises(Stop):
        gimpx.Scene.from_toml(toml).run(directory=folder / "out", progress=stop_after(2))
    assert read_checkpoint(folder / "out").step_index == 2
    return folder / "out", text


def _resume_cli(tmp_path: Path, out: Path, text: str, capsys) -> tuple[int, str, str]:
    from gimpx.cli import main

    toml = tmp_path / "block.toml"
    toml.write_text(text)
    code = main(["run", str(toml), "--out", str(out), "--resume"])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    ("old", "new", "changes"),
    [
        ("E = 1.0e4\nnu = 0.3\nsigma_y = 10.0", "E = 5.0e4\nnu = 0.3\nsigma_y = 100.0",
         "material.E 10000.0 -> 50000.0, material.sigma_y 10.0 -> 100.0"),
        ("value = -0.05", "value = -0.08", "effects[2].value -0.05 -> -0.08"),
    ],
    ids=["material", "platen displacement"],
)
def test_resume_refuses_a_changed_scene_naming_each_change(interrupted_block, tmp_path,
                                                           capsys, old, new, changes):
    out, text = interrupted_block
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    assert old in text
    code, stdout, stderr = _resume_cli(tmp_path, out, text.replace(old, new), capsys)
    assert code == 2
    assert stderr == (f"gimpx: error: the scene changed since the checkpoint: {changes}; "
                      "rerun without --resume (add --overwrite to replace the old run)\n")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before  # nothing touched
    # the Python API refuses it too
    changed = tmp_path / "block.toml"
    with pytest.raises(gimpx.GimpxError, match="the scene changed since the checkpoint"):
        resume(gimpx.Scene.from_toml(changed), out)


@pytest.mark.parametrize(
    ("old", "new", "accepted", "steps"),
    [
        ("[loading]", "[output]\nevery = 2\n\n[loading]", "output.every 1.0 -> 2.0", 4),
        ("[loading]", "[solver]\nmax_iterations = 40\n\n[loading]",
         "solver.max_iterations 25.0 -> 40.0", 4),
        ("factors = [0.25, 0.5, 0.75, 1.0]", "factors = [0.25, 0.5, 0.75, 1.0, 1.25, 1.5]",
         "loading.factors after the completed step 2: [0.75, 1.0] -> [0.75, 1.0, 1.25, 1.5]",
         6),
    ],
    ids=["output every", "solver iterations", "appended load steps"],
)
def test_resume_accepts_output_settings_and_appended_steps(interrupted_block, tmp_path,
                                                           capsys, old, new, accepted, steps):
    import shutil

    source, text = interrupted_block
    out = tmp_path / "out"
    shutil.copytree(source, out)
    assert old in text
    code, stdout, stderr = _resume_cli(tmp_path, out, text.replace(old, new), capsys)
    assert code == 0, stderr
    assert ("gimpx: accepted change since the checkpoint (it cannot alter the completed "
            f"steps): {accepted}\n") in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert [s["step"] for s in summary["steps"]] == list(range(1, steps + 1))


# -- a real kill ----------------------------------------------------------------------------------
BLOCK_STEPS = 40
BLOCK = compressed_block_toml((4, 6), 0.05, BLOCK_STEPS)


def _checkpoint_step(out: Path) -> int:
    try:
        return int(json.loads((out / "checkpoint" / "checkpoint.json").read_text())["step_index"])
    except (OSError, ValueError, KeyError):
        return 0


def _gimpx(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "gimpx.cli", *args], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, **kwargs)


def test_sigkill_then_resume_equals_uninterrupted_run(tmp_path):
    toml = tmp_path / "block.toml"
    toml.write_text(BLOCK)
    out = tmp_path / "out"
    with open(tmp_path / "first.err", "wb") as err:
        proc = _gimpx("run", str(toml), "--out", str(out), stderr=err)
        deadline = time.monotonic() + 120.0
        while _checkpoint_step(out) < 4 and proc.poll() is None:
            assert time.monotonic() < deadline, "the run wrote no checkpoint in 120 s"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert proc.returncode == -signal.SIGKILL, (tmp_path / "first.err").read_text()
    killed_at = _checkpoint_step(out)
    assert 4 <= killed_at < BLOCK_STEPS

    # what the killed run leaves is readable: the PVD is well-formed XML listing complete files
    listed = [d.get("file") for d in ET.parse(out / "particles.pvd").getroot().iter("DataSet")]
    assert len(listed) >= killed_at
    for vtp in sorted((out / "particles").glob("step_*.vtp")):  # also any written after
        arrays = read_vtp_arrays(vtp)
        assert arrays["stress"].shape == (64, 9) and np.all(np.isfinite(arrays["stress"]))
    assert all((out / f).is_file() for f in listed)
    json.loads((out / "summary.json").read_text())

    resumed = subprocess.run([sys.executable, "-m", "gimpx.cli", "run", str(toml), "--out",
                              str(out), "--resume"], cwd=REPO, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming {toml} at step {killed_at}/{BLOCK_STEPS}" in resumed.stderr

    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert [s["step"] for s in summary["steps"]] == list(range(1, BLOCK_STEPS + 1))
    assert summary["resumed_from_steps"] == [killed_at]
    listed = [d.get("file") for d in ET.parse(out / "particles.pvd").getroot().iter("DataSet")]
    assert listed == [f"particles/step_{k:05d}.vtp" for k in range(1, BLOCK_STEPS + 1)]

    reference = gimpx.Scene.from_toml(toml).run()
    assert reference.points.state["eq_plastic_strain"].max() > 1e-3
    expected = point_arrays(reference.points)
    final = read_vtp_arrays(out / listed[-1])
    for name in ("displacement", "stress", "strain", "volume", "plastic_strain",
                 "eq_plastic_strain"):
        scale = max(1.0, float(np.abs(expected[name]).max()))
        assert np.abs(final[name] - expected[name]).max() <= TOL * scale, name
    for k, step in enumerate(summary["steps"]):
        assert step["iterations"] == reference.history[k].iterations
