# gimpx: `make demo` runs the default scene, `make test` the test suite.
# Both create .venv on first use (a Python >= 3.12 is found on PATH or in pyenv).
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= results/column_2d

.PHONY: demo test bench lint install clean

$(STAMP): pyproject.toml
	@tools/bootstrap.sh

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m gimpx.cli demo column_2d --out $(OUT) --screenshot --overwrite

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m pytest -q -m slow
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check gimpx tests demos benchmarks

clean:
	rm -rf $(VENV) results
