"""The gimpx command line: `run` on the self-weight column, errors, progress, demos."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import compressed_block_toml

import gimpx
from gimpx.cli import StepProgress, main
from gimpx.io import read_vtp_arrays
from gimpx.solver import StepRecord

REPO = Path(__file__).resolve().parents[1]
COLUMN = REPO / "demos" / "scenes" / "column_2d.toml"
RHO, G, H = 80.0, 10.0, 10.0  # as in column_2d.toml


def test_run_column_writes_output_and_matches_self_weight_stress(tmp_path, capsys):
    out = tmp_path / "column"
    code = main(["run", str(COLUMN), "--out", str(out), "--screenshot"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "step 1/2" in err and "step 2/2" in err and "residual" in err

    assert (out / "particles.pvd").is_file()
    assert (out / "particles" / "step_00002.vtp").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert len(summary["steps"]) == 2
    png = out / "particles.png"
    assert png.is_file() and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    arrays = read_vtp_arrays(out / "particles" / "step_00002.vtp")
    stress_yy = arrays["stress"][:, 4]
    Y = arrays["X0"][:, 1]
    volume = arrays["volume"]
    exact = -RHO * G * (H - Y)
    # uGIMP with 2 points per cell: the stress is constant over a cell, so the pointwise error
    # is up to rho g h / 4 = 0.025 rho g H; the volume-weighted mean must stay below 0.03.
    error = np.sum(volume * np.abs(stress_yy - exact)) / np.sum(volume) / (RHO * G * H)
    assert error < 0.03
    # the cell averages carry the weight: the mean over the reference volume is -rho g H / 2
    volume0 = arrays["volume0"]
    mean = np.sum(volume0 * stress_yy) / np.sum(volume0)
    assert mean == pytest.approx(-RHO * G * H / 2, rel=1e-3)


def _scene_with(tmp_path: Path, old: str, new: str) -> Path:
    text = COLUMN.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("E = 1.0e6", "E = -1.0", "Young's modulus E must be > 0"),
        ("E = 1.0e6", "Young = 1.0e6", "Unknown key 'Young'"),
        ('scheme = "ugimp"', 'scheme = "ugmp"', "unknown scheme 'ugmp'"),
    ],
)
def test_run_bad_scene_exits_2_with_message(tmp_path, capsys, old, new, expected):
    out = tmp_path / "out"
    code = main(["run", str(_scene_with(tmp_path, old, new)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("gimpx: error: ")
    assert expected in err
    assert "Traceback" not in err
    assert not (out / "summary.json").exists()


def test_run_missing_scene_and_unknown_field(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path)]) == 2
    assert "scene file not found" in capsys.readouterr().err
    # an unknown screenshot field is reported before anything runs
    out = tmp_path / "out"
    code = main(["run", str(COLUMN), "--out", str(out), "--screenshot", "--field", "strss_yy"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown field 'strss_yy'" in err and "stress_yy" in err
    assert not (out / "summary.json").exists()


def test_run_steps_override(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["run", str(COLUMN), "--out", str(out), "--steps", "3"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    factors = [s["load_factor"] for s in summary["steps"]]
    np.testing.assert_allclose(factors, [1 / 3, 2 / 3, 1.0])
    assert "step 3/3" in capsys.readouterr().err
    assert main(["run", str(COLUMN), "--out", str(out), "--steps", "0"]) == 2
    assert "--steps must be a positive integer" in capsys.readouterr().err


def _record(step: int) -> StepRecord:
    return StepRecord(step=step, load_factor=0.5 * step, iterations=3,
                      residuals=[1.0, 1e-3, 2.5e-11], cuts=0, wall_time=0.25, active_nodes=8)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_lines_and_terminal_bar():
    plain = io.StringIO()
    progress = StepProgress(plain)
    progress.start(2)
    progress(_record(1), 2)
    progress(_record(2), 2)
    progress.close()
    lines = plain.getvalue().splitlines()
    assert len(lines) == 2 and "\r" not in plain.getvalue()
    assert lines[0].split()[:2] == ["step", "1/2"]
    assert "load factor 0.5" in lines[0] and "newton  3" in lines[0]
    assert "residual 2.50e-11" in lines[0] and "0.25 s" in lines[0]

    tty = _Terminal()
    progress = StepProgress(tty, width=10)
    progress.start(2)
    progress(_record(1), 2)
    text = tty.getvalue()
    assert "[#####-----] 1/2" in text and "step 1/2" in text and "\r" in text


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"gimpx {gimpx.__version__}"


FAKE_DEMO = '''"""A fake column for the listing.

Second line that the listing does not show.
"""
from pathlib import Path


def main(out: Path, screenshot: bool = False) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "ran.txt").write_text(f"screenshot={screenshot}")
'''


@pytest.fixture
def demos(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "demos"
    folder.mkdir()
    (folder / "fake_column.py").write_text(FAKE_DEMO)
    (folder / "_shared.py").write_text('"""Not a demo."""\n')
    (folder / "no_doc.py").write_text("def main(out, screenshot=False):\n    return 3\n")
    monkeypatch.setenv("GIMPX_DEMOS", str(folder))
    return folder


def test_demo_listing(demos, capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "fake_column  A fake column for the listing." in out
    assert "no_doc" in out
    assert "_shared" not in out and "Second line" not in out


def test_demo_runs_main(demos, tmp_path, capsys):
    target = tmp_path / "result"
    assert main(["demo", "fake_column", "--out", str(target), "--screenshot"]) == 0
    assert (target / "ran.txt").read_text() == "screenshot=True"
    assert main(["demo", "no_doc", "--out", str(target)]) == 3  # main's int is the exit code


def test_demo_unknown_name_suggests_close_match(demos, capsys):
    assert main(["demo", "fake_colum"]) == 2
    err = capsys.readouterr().err
    assert "unknown demo 'fake_colum'" in err
    assert "Did you mean 'fake_column'?" in err
    assert "fake_column, no_doc" in err


def test_demo_refuses_an_out_holding_a_run_unless_overwrite(demos, tmp_path, capsys):
    target = tmp_path / "result"
    (target / "particles").mkdir(parents=True)
    (target / "summary.json").write_text("{}")
    assert main(["demo", "fake_column", "--out", str(target)]) == 2
    _one_error_line(capsys.readouterr().err, "already holds a gimpx run (summary.json, "
                    "particles): add --overwrite to replace it, or choose another --out "
                    "directory.")
    assert not (target / "ran.txt").exists()
    assert main(["demo", "fake_column", "--out", str(target), "--overwrite"]) == 0
    assert sorted(p.name for p in target.iterdir()) == ["ran.txt"]


def test_demo_listing_names_the_scenes_and_a_scene_is_not_a_demo(demos, capsys):
    (demos / "scenes").mkdir()
    (demos / "scenes" / "only_scene.toml").write_text("# A scene.\n[grid]\n")
    assert main(["demo"]) == 0
    assert "scenes (run one with: gimpx run NAME --out DIR): only_scene" in (
        capsys.readouterr().out)
    assert main(["demo", "only_scene"]) == 2
    _one_error_line(capsys.readouterr().err, "'only_scene' is a scene: run it with gimpx run "
                    "only_scene --out DIR.")


def test_demo_missing_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GIMPX_DEMOS", str(tmp_path / "nowhere"))
    assert main(["demo"]) == 2
    assert "no demos directory" in capsys.readouterr().err


# -- run directories ------------------------------------------------------------------------------
def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_directory_holding_a_run_is_refused_then_overwritten_keeping_user_files(tmp_path,
                                                                                  capsys):
    out = tmp_path / "column"
    assert main(["run", str(COLUMN), "--out", str(out)]) == 0
    capsys.readouterr()
    before = _tree(out)
    code = main(["run", str(COLUMN), "--out", str(out), "--steps", "3"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == (f"gimpx: error: {out} already holds a gimpx run (summary.json, "
                   "particles.pvd, checkpoint, particles): add --overwrite to replace it, "
                   "--resume to continue it, or choose another --out directory.\n")
    assert _tree(out) == before  # nothing touched

    (out / "notes.txt").write_text("mine")
    (out / "particles" / "step_00099.vtp").write_text("stale")
    assert main(["run", str(COLUMN), "--out", str(out), "--steps", "3", "--overwrite"]) == 0
    err = capsys.readouterr().err
    assert (f"gimpx: removed the earlier run in {out} (checkpoint/, grid/, grid.pvd, "
            "particles/, particles.pvd, reactions.csv, summary.json)") in err
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in (out / "particles").iterdir()) == [
        "step_00001.vtp", "step_00002.vtp", "step_00003.vtp"]
    assert len(json.loads((out / "summary.json").read_text())["steps"]) == 3


def test_a_failed_rerun_never_replaces_a_completed_run(tmp_path, capsys):
    out = tmp_path / "column"
    assert main(["run", str(COLUMN), "--out", str(out)]) == 0
    before = _tree(out)
    # a scene that fails during its run (Newton gets one iteration for a plastic step) ...
    failing = tmp_path / "failing.toml"
    failing.write_text(compressed_block_toml((2, 3), 0.05, 1, solver="[solver]\n"
                                             "max_iterations = 1\nmax_cuts = 0\n"))
    assert main(["run", str(failing), "--out", str(tmp_path / "fails")]) == 2
    assert "did not converge" in capsys.readouterr().err
    # ... is refused into the completed run's directory; an invalid scene with --overwrite
    # fails before the old run is removed
    assert main(["run", str(failing), "--out", str(out)]) == 2
    bad = _scene_with(tmp_path, "E = 1.0e6", "E = -1.0")
    assert main(["run", str(bad), "--out", str(out), "--overwrite"]) == 2
    capsys.readouterr()
    assert _tree(out) == before
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def _one_error_line(err: str, expected: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gimpx: error: ") and expected in lines[0], err


def test_out_that_is_a_file_or_lies_under_a_file(tmp_path, capsys):
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    assert main(["run", str(COLUMN), "--out", str(afile)]) == 2
    _one_error_line(capsys.readouterr().err, f"--out {afile} is an existing file, not a "
                    "directory")
    assert main(["run", str(COLUMN), "--out", str(afile / "sub" / "out")]) == 2
    _one_error_line(capsys.readouterr().err, f"lies under the file {afile}, which is not a "
                    "directory")
    assert afile.read_text() == "x"


def test_a_file_system_failure_during_the_run_is_one_line(tmp_path, capsys, monkeypatch):
    import gimpx.io

    def disk_full(path, *args, **kwargs):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(gimpx.io, "write_vtp", disk_full)
    out = tmp_path / "out"
    assert main(["run", str(COLUMN), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    vtp = out / "particles" / "step_00001.vtp"
    assert err.splitlines()[-1] == (f"gimpx: error: No space left on device ({vtp}): check that "
                                    "the output directory is writable and has space.")
    assert "Traceback" not in err


def _unwritable(tmp_path: Path) -> Path:
    """A directory path that cannot be created or written, also by root."""
    if os.getuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        return locked / "out"
    probe = Path("/sys/gimpx-probe")  # sysfs refuses new entries, even to root
    try:
        probe.mkdir()
    except OSError:
        return Path("/sys/gimpx-out")
    probe.rmdir()
    pytest.skip("no directory here refuses writes to root")


def test_unwritable_output_directory(tmp_path, capsys):
    out = _unwritable(tmp_path)
    assert main(["run", str(COLUMN), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    _one_error_line(err, f"{out.parent}")
    assert "writ" in err and "Traceback" not in err
    assert not out.exists()


def test_scene_not_utf8_missing_or_a_directory(tmp_path, capsys):
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes(b"# caf\xe9\n" + COLUMN.read_bytes())
    assert main(["run", str(latin1), "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys.readouterr().err, f"{latin1} is not UTF-8 text (byte 0xe9 on line "
                    "1): save the scene as UTF-8.")
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys.readouterr().err, "scene file not found")
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys.readouterr().err, "is a directory: give a TOML scene file")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [(["run", str(COLUMN), "--out", "x", "--overwrite", "--resume"],
      "argument --resume: not allowed with argument --overwrite (see 'gimpx run --help')"),
     (["run"], "the following arguments are required: SCENE (see 'gimpx run --help')"),
     (["rn"], "argument COMMAND: invalid choice: 'rn'")],
    ids=["overwrite and resume", "no scene", "unknown command"],
)
def test_usage_mistakes_are_one_line(tmp_path, capsys, monkeypatch, argv, expected):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    _one_error_line(captured.err, expected)
    assert captured.out == "" and not any(tmp_path.iterdir())


MPIEXEC = Path(sys.executable).parent / "mpiexec"


@pytest.mark.skipif(not MPIEXEC.exists(), reason=f"no mpiexec next to {sys.executable}")
def test_an_error_under_mpi_is_printed_once(tmp_path):
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    result = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-m", "gimpx.cli", "run",
                             str(COLUMN), "--out", str(afile / "out")], capture_output=True,
                            text=True, timeout=300, env=env, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    _one_error_line(result.stderr, "lies under the file")


# -- run size -------------------------------------------------------------------------------------
def _meminfo_gib() -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemTotal:"):
            return int(line.split()[1]) * 1024 / 2**30
    raise AssertionError("no MemTotal")


@pytest.mark.parametrize(
    ("old", "new", "mostly"),
    [("steps = 2", "steps = 1e9", "1e+09 load steps"),
     # 1e10 cells, 10/12 of them in the body, 2 x 2 points per cell
     ("cells = [1, 12]", "cells = [1e5, 1e5]", "3.33e+10 material points")],
    ids=["steps", "cells"],
)
def test_a_run_too_big_for_the_machine_is_refused_before_allocation(tmp_path, capsys,
                                                                    monkeypatch, old, new,
                                                                    mostly):
    if not Path("/proc/meminfo").is_file() or _meminfo_gib() > 250:
        pytest.skip("needs /proc/meminfo and a machine with less than 250 GiB")
    import gimpx.scene

    def no_allocation(*args, **kwargs):
        raise AssertionError("the grid was built")

    monkeypatch.setattr(gimpx.scene.toml.BackgroundGrid, "box", no_allocation)
    out = tmp_path / "out"
    assert main(["run", str(_scene_with(tmp_path, old, new)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    _one_error_line(err, "the run needs at least ")
    assert f"mostly for {mostly}, but the machine has {_meminfo_gib():.3g} GiB of memory" in err
    assert err.rstrip().endswith("use fewer cells, points or load steps.")
    assert not out.exists()


def test_check_run_size_estimate_and_refusal():
    from gimpx.rundir import check_run_size

    # 2D: 100 cells x 500 B + 400 points x 1000 B + 5 steps x 300 B
    assert check_run_size([10, 10], 5, 400, memory=10**6) == 451_500
    with pytest.raises(gimpx.GimpxError, match="mostly for 400 material points, but the "
                       "machine has 0.000373 GiB of memory"):
        check_run_size([10, 10], 5, 400, memory=400_000)


# -- [output] directory ---------------------------------------------------------------------------
def test_output_directory_of_the_scene_and_out_override(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene = tmp_path / "scene.toml"
    scene.write_text(COLUMN.read_text() + '\n[output]\ndirectory = "from_scene"\n')
    assert main(["run", str(scene)]) == 0
    assert json.loads((tmp_path / "from_scene" / "summary.json").read_text())["status"] == (
        "completed")
    assert main(["run", str(scene), "--out", "elsewhere"]) == 0
    err = capsys.readouterr().err
    assert "gimpx: --out elsewhere overrides the scene's [output] directory = 'from_scene'" in err
    assert (tmp_path / "elsewhere" / "summary.json").is_file()
    assert main(["run", str(COLUMN)]) == 2
    _one_error_line(capsys.readouterr().err, "no output directory: give --out DIR")


# -- progress, logging, quiet ---------------------------------------------------------------------
def test_progress_eta_from_the_mean_step_time():
    from gimpx.cli import format_duration

    tty = _Terminal()
    progress = StepProgress(tty, width=4)
    progress.start(4)
    first, second = _record(1), _record(2)
    first.wall_time, second.wall_time = 2.0, 4.0
    progress(first, 4)
    bar = tty.getvalue().rsplit("\r\033[K", 1)[-1]
    assert bar.startswith("[#---] 1/4  ") and bar.endswith(" s  ETA 6.0 s")  # 2 s x 3 left
    progress(second, 4)
    assert tty.getvalue().endswith("  ETA 6.0 s")  # mean 3 s x 2 steps left
    assert "4.00 s  ETA 6.0 s\n" in tty.getvalue()  # the step line too
    assert [format_duration(s) for s in (0.04, 59.94, 65.0, 3599.4, 7260.0)] == [
        "0.0 s", "59.9 s", "1 min 05 s", "59 min 59 s", "2 h 01 min"]


def test_library_messages_go_through_the_gimpx_logger_and_quiet_silences(tmp_path, capsys):
    import logging

    from gimpx.cli import configure_logging, reset_logging

    configure_logging(quiet=False)
    logging.getLogger("gimpx").info("hello")
    configure_logging(quiet=True)
    logging.getLogger("gimpx").info("hidden")
    logging.getLogger("gimpx").warning("shown")
    reset_logging()
    assert capsys.readouterr().err == "gimpx: hello\ngimpx: shown\n"

    out = tmp_path / "q"
    assert main(["--quiet", "run", str(COLUMN), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.splitlines() == [str(out / "particles.pvd"), str(out / "summary.json")]


# -- shipped scenes -------------------------------------------------------------------------------
def test_scenes_listing_and_run_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["scenes"]) == 0
    listing = capsys.readouterr().out
    assert "column_2d  A 2D plane-strain column under its own weight" in listing
    assert main(["run", "column_2d", "--out", "col"]) == 0
    assert json.loads((tmp_path / "col" / "summary.json").read_text())["scene"] == "column_2d"
    capsys.readouterr()
    assert main(["run", "colum_2d", "--out", "col2"]) == 2
    _one_error_line(capsys.readouterr().err, "scene file not found: colum_2d (shipped scenes, "
                    "run by name: column_2d)")
