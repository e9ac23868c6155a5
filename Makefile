# gimpx: `make demo` runs the default scene, `make test` the test suite, `make docs` the site.
# Both create .venv on first use (a Python >= 3.12 is found on PATH or in pyenv).
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= results/column_2d

.PHONY: demo test bench docs lint install clean

$(STAMP): pyproject.toml
	@tools/bootstrap.sh

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m gimpx.cli demo column_2d --out $(OUT) --screenshot --overwrite

test: $(STAMP)
	$(PY) -m pytest -q

# the documentation site with every demo executed (reduced runs): docs/_build/html/index.html
docs: $(STAMP)
	GIMPX_DOCS_EXECUTE=1 $(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

bench: $(STAMP)
	$(PY) -m pytest -q -m slow
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check gimpx tests demos benchmarks

clean:
	rm -rf $(VENV) results docs/_build docs/demos docs/api.md
