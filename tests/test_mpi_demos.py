"""The demos under MPI: ``demos/column_2d.py`` on 2 ranks writes the serial run's results.

The demo runs in this process (1 rank) and under ``mpiexec -n 2``; rank 0 writes
``column_2d.json`` from the gathered points, which must equal the serial file (the same keys,
integers exactly, floats to 1e-9 relative). About 10 s.
"""

from __future__ import annotations

import json
import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

DEMO = Path(__file__).resolve().parents[1] / "demos" / "column_2d.py"
MPIEXEC = Path(sys.executable).parent / "mpiexec"
TOLERANCE = 1e-9

pytestmark = pytest.mark.skipif(
    not MPIEXEC.exists(), reason=f"no mpiexec next to {sys.executable}: cannot run 2 ranks")

RUN = ("import runpy, sys; "
       "runpy.run_path(sys.argv[1])['main'](out=sys.argv[2], screenshot=False)")


def test_column_2d_on_two_ranks_gives_the_serial_results(tmp_path):
    returned = runpy.run_path(str(DEMO))["main"](out=tmp_path / "serial", screenshot=False)
    serial = json.loads((tmp_path / "serial" / "column_2d.json").read_text())
    assert returned == serial

    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    done = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-c", RUN, str(DEMO),
                           str(tmp_path / "mpi2")], capture_output=True, text=True,
                          timeout=120, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    parallel = json.loads((tmp_path / "mpi2" / "column_2d.json").read_text())
    assert parallel.keys() == serial.keys()
    assert parallel["points"] == serial["points"] == 80  # all the points, not rank 0's
    assert parallel["iterations"] == serial["iterations"]
    assert parallel["error"] == pytest.approx(serial["error"], rel=TOLERANCE, abs=0.0)
    # printed once, by rank 0
    assert done.stdout.count("column_2d: 80 points") == 1, done.stdout
    summary = json.loads((tmp_path / "mpi2" / "summary.json").read_text())
    assert summary["ranks"] == 2
