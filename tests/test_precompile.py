"""`gimpx precompile` compiles what a run calls: after it, runs compile nothing.

The precompile and the runs after it each take a fresh process with an empty numba cache
(``NUMBA_CACHE_DIR``), so the check does not depend on what an earlier install or test left
in the cache. The runs after it use gimpx's own size policy (the compiled kernels from
``gimpx.dispatch.SMALL`` points on), at sizes where it takes the compiled kernels: the Hencky
column of benchmarks/process_cost.py (4096 points), a Drucker-Prager block with moving points
and a platen on the particles, and the gradient-regularised von Mises band at finite strain.
numba's compile events are counted in the second process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gimpx import dispatch

ROOT = Path(__file__).resolve().parents[1]

RUNS = """
import json
import dolfinx_solver  # noqa: F401
from numba.core import event

compiled = []


class Count(event.Listener):
    def on_start(self, ev):
        pass

    def on_end(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__qualname__)


event.register("numba:compile", Count())
from gimpx import problems
from gimpx.kinematics import FiniteStrain
from gimpx.materials import DruckerPrager
from gimpx.solver import Solver


def run(problem):
    solver = Solver(problem.scene)
    for k, factor in enumerate(problem.scene.loading.factors(), start=1):
        solver.advance(float(factor), k)
    count = solver.points.count
    solver.close()
    return count


column = problems.column_problem(2, 1024, 2, scheme="cpgimp", steps=2, E=1e6, height=50.0,
                                 headroom=0)
column.scene.effects.append(FiniteStrain())
sizes = [run(column)]
block = problems.shear_band_block(
    24, False, displacements=(0.002, 0.004, 0.005, 0.006, 0.007), empty_cells=2,
    move_points=True, following_platen=True,
    material=DruckerPrager(1000.0, 0.3, 1.0, 20.0, 5.0, hardening=0.0))
sizes.append(run(block))
band = problems.shear_band_block(24, True, displacements=(0.002, 0.003, 0.004),
                                finite_strain=True, move_points=True)
sizes.append(run(band))
print(json.dumps({"compiled": sorted(set(compiled)), "sizes": sizes}))
"""


def _python(code: str, cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, *code], env=env, capture_output=True, text=True,
                          timeout=900, check=False)


def test_a_run_after_precompile_compiles_nothing(tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    done = _python(["-m", "gimpx.cli", "precompile"], cache)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "kernels compiled in" in done.stdout
    assert any(cache.rglob("*.nbi")), "the precompile stored nothing in numba's cache"
    runs = _python(["-c", RUNS], cache)
    assert runs.returncode == 0, runs.stderr[-3000:]
    result = json.loads(runs.stdout.strip().splitlines()[-1])
    assert min(result["sizes"]) >= dispatch.SMALL  # the compiled kernels ran
    assert result["compiled"] == []


def test_compiled_at_every_size_lowers_the_threshold_for_its_block_only():
    if dispatch.numba is None:
        pytest.skip("numba is not installed")
    small = dispatch.SMALL
    assert not dispatch.use_compiled(small - 1, None)
    with dispatch.compiled_at_every_size():
        assert dispatch.use_compiled(1, None)
        assert not dispatch.use_compiled(1, False)  # a forced path stays forced
        assert not dispatch.use_compiled(1, None, small=10)  # an explicit threshold stays
    assert dispatch.SMALL == small
    assert not dispatch.use_compiled(small - 1, None)
