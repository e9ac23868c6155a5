"""A plain (non-editable) install ships the demos and the scenes: `gimpx demo`, `gimpx scenes`
and `gimpx run column_2d` work from an empty directory with nothing but the installed wheel."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_packaged():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "gimpx").rglob(
        "__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages"


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, str]:
    """The wheel built from this checkout, installed into a folder of its own; the
    environment that runs it (that folder first on the path, nothing of the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp / "dist"), str(REPO)], check=True, timeout=300,
                   capture_output=True)
    wheel = next((tmp / "dist").glob("gimpx-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(tmp / "site"), str(wheel)], check=True, timeout=300,
                   capture_output=True)
    env = {k: v for k, v in os.environ.items() if k not in ("GIMPX_DEMOS", "PYTHONPATH")}
    env.update(PYTHONPATH=str(tmp / "site"), OMP_NUM_THREADS="1")
    empty = tmp / "empty"
    empty.mkdir()
    return {"site": str(tmp / "site"), "cwd": str(empty), **{"env": env}}


def _gimpx(installed, *args: str) -> subprocess.CompletedProcess:
    script = Path(installed["site"]) / "bin" / "gimpx"
    return subprocess.run([sys.executable, str(script), *args], cwd=installed["cwd"],
                          env=installed["env"], capture_output=True, text=True, timeout=300)


def test_installed_gimpx_lists_demos_and_scenes_from_an_empty_directory(installed):
    where = subprocess.run([sys.executable, "-c", "import gimpx; print(gimpx.__file__)"],
                           cwd=installed["cwd"], env=installed["env"], capture_output=True,
                           text=True, timeout=120, check=True).stdout.strip()
    assert Path(where).is_relative_to(installed["site"])  # not the checkout
    result = _gimpx(installed, "demo")
    assert result.returncode == 0, result.stderr
    demos = Path(installed["site"]) / "gimpx" / "demos"
    assert f"demos in {demos}" in result.stdout
    assert "column_2d" in result.stdout and "compression_block" in result.stdout
    scenes = _gimpx(installed, "scenes")
    assert scenes.returncode == 0 and "column_2d" in scenes.stdout


def test_installed_gimpx_runs_the_readme_scene_by_name(installed):
    result = _gimpx(installed, "run", "column_2d", "--out", "column")
    assert result.returncode == 0, result.stderr
    summary = json.loads((Path(installed["cwd"]) / "column" / "summary.json").read_text())
    assert summary["status"] == "completed" and len(summary["steps"]) == 2


def test_installed_gimpx_runs_a_demo(installed):
    result = _gimpx(installed, "demo", "column_1d", "--out", "demo")
    assert result.returncode == 0, result.stderr
    assert any((Path(installed["cwd"]) / "demo").iterdir())
