"""Sphinx configuration of the gimpx documentation (``make docs``).

The pages are the MyST Markdown files of this folder. Each demo (``demos/NAME.py``, a
jupytext percent script) becomes a notebook page ``demos/NAME.ipynb``, generated here at every
build: the demo's own cells, then one cell that runs ``main`` in the reduced mode of
:data:`DOCS_RUNS` and shows the pictures it wrote. With ``GIMPX_DOCS_EXECUTE=1`` (``make
docs``) myst-nb executes those notebooks, so every figure on a demo page is made by that
build; without it (the test suite's build) the pages are rendered without running them. The
API reference (``api.md``) lists every name of ``gimpx.__all__`` and the term and material
interfaces, from their docstrings (Google style, read by napoleon).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import gimpx  # noqa: E402

project = "gimpx"
author = "gimpx developers"
release = gimpx.__version__
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
html_theme = "pydata_sphinx_theme"
html_title = "gimpx"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
exclude_patterns = ["_build", "examples", "results", "**.ipynb_checkpoints"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]  # pages start at level 2 below their title in places
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
nb_execution_mode = "force" if os.environ.get("GIMPX_DOCS_EXECUTE") == "1" else "off"
nb_execution_timeout = 1800
nb_execution_raise_on_error = True
nb_merge_streams = True

#: the reduced run of each demo in the documentation build: keyword arguments of ``main``
#: and what the page says about it (the full run's numbers are in docs/results/NAME.json)
DOCS_RUNS: dict[str, dict] = {
    "shear_band": {"kwargs": {"grids": (20,)}, "note": "one grid (20 x 40 cells) instead of four"},
    "strip_footing": {"kwargs": {"grids": (2, 4), "locking_grids": (2,)},
                      "note": "the two coarser grids"},
    "footing_band": {"kwargs": {"grids": (8,)}, "note": "one grid (h = B/8) instead of three"},
    "compression_band": {"kwargs": {"grids": (20,), "local_grids": ()},
                         "note": "one grid (20 cells across), gradient model only"},
}


def demo_notebook(path: Path, target: Path) -> None:
    """Write the notebook page of the demo ``path``: its cells without the ``__main__`` block,
    a note on the reduced run, a cell that runs it and shows its pictures."""
    import jupytext
    import nbformat

    name = path.stem
    text = path.read_text()
    text = re.split(r"\nif __name__ == \"__main__\":\n", text)[0]
    nb = jupytext.reads(text, fmt="py:percent")
    run = DOCS_RUNS.get(name, {"kwargs": {}, "note": "the full run"})
    stored = ROOT / "docs" / "results" / f"{name}.json"
    where = (f"The numbers quoted in the documentation are those of the full run, stored in "
             f"`docs/results/{name}.json` (written by `python demos/{name}.py`)."
             if stored.exists() else "")
    nb.cells.append(nbformat.v4.new_markdown_cell(
        f"## Running it\n\nThis page ran the demo in the documentation build with "
        f"{run['note']} (`main(**{run['kwargs']!r})`). {where}"))
    out = f"../_build/demo_runs/{name}"  # the notebook runs in docs/demos/
    nb.cells.append(nbformat.v4.new_code_cell(
        "from pathlib import Path\n"
        "from IPython.display import Image, display\n\n"
        f"result = main(out={out!r}, screenshot=True, **{run['kwargs']!r})\n"
        f"for png in sorted(Path({out!r}).rglob('*.png')):\n"
        "    display(Image(filename=str(png)))"))
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    target.parent.mkdir(exist_ok=True)
    nbformat.write(nb, target)


def api_page(target: Path) -> None:
    """Write ``api.md``: every public name of gimpx, then the interfaces to extend it."""
    lines = ["# API reference", "", "Every name of `gimpx.__all__`, then the interfaces that "
             "terms and materials implement (docs/extending.md shows how).", "",
             "## gimpx", ""]
    for name in sorted(gimpx.__all__, key=str.lower):
        obj = getattr(gimpx, name)
        kind = "autoclass" if isinstance(obj, type) else "autofunction"
        options = "   :members:\n" if kind == "autoclass" else ""
        lines += ["```{eval-rst}", f".. {kind}:: gimpx.{name}", options.rstrip(), "```", ""]
    lines += ["## The term protocol", "", "```{eval-rst}", ".. automodule:: gimpx.terms.base",
              "   :members: Term, StepData, Iterate, Residual, Tangent, PointResponse, "
              "LawResponse, FieldSpace, Constraint", "```", "",
              "## The material interface", "", "```{eval-rst}",
              ".. automodule:: gimpx.materials.base", "   :members: Material, MaterialResponse",
              "```", "",
              "## Validation problems", "", "```{eval-rst}", ".. automodule:: gimpx.problems",
              "   :members: Problem", "```", ""]
    target.write_text("\n".join(line for line in lines if line is not None) + "\n")


#: where the demos of an executed build write (emptied at every build)
RUNS = HERE / "_build" / "demo_runs"
if nb_execution_mode != "off" and RUNS.exists():
    import shutil

    shutil.rmtree(RUNS)
#: ``GIMPX_DOCS_DEMOS=a,b`` builds the pages of those demos only (while writing the docs)
ONLY = {n for n in os.environ.get("GIMPX_DOCS_DEMOS", "").split(",") if n}
for old in (HERE / "demos").glob("*.ipynb"):
    old.unlink()
for demo in sorted((ROOT / "demos").glob("*.py")):
    if not demo.name.startswith("_") and (not ONLY or demo.stem in ONLY):
        demo_notebook(demo, HERE / "demos" / f"{demo.stem}.ipynb")
api_page(HERE / "api.md")
