#!/usr/bin/env bash
# Create .venv with a Python >= 3.12 and install gimpx with its extras (DOLFINx wheel, PyVista,
# matplotlib, pytest), then compile its kernels (gimpx precompile). Called by make when
# pyproject.toml is newer than the last install.
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-$(tools/find_python.sh)} || exit 1
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import sys; sys.exit(sys.version_info < (3, 12))'; then
  echo "gimpx: creating .venv with $PY"
  rm -rf .venv
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[all]"
# compile the kernels once into numba's cache, so that the first run does not pay for it
.venv/bin/python -m gimpx.cli precompile \
  || echo "gimpx: precompile did not finish; the kernels will compile on their first use instead"
touch .venv/.installed
