"""The documentation site builds with warnings as errors (demos rendered, not executed: `make
docs` executes them), its API reference covers every public name, a broken internal link fails
the build, and every demo opens as a notebook."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import gimpx

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("sphinx")
pytest.importorskip("myst_nb")


def build(source: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                           "html", str(source), str(out)], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("html")
    done = build(ROOT / "docs", out)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_the_site_builds_without_a_warning_and_has_every_page(site):
    pages = {p.stem for p in (ROOT / "docs").glob("*.md")}
    built = {p.stem for p in site.glob("*.html")}
    assert pages <= built, pages - built
    demos = {p.stem for p in (ROOT / "demos").glob("*.py") if not p.name.startswith("_")}
    assert demos == {p.stem for p in (site / "demos").glob("*.html")}


def test_the_api_reference_covers_every_public_name(site):
    html = (site / "api.html").read_text()
    missing = [name for name in gimpx.__all__ if f'id="gimpx.{name}"' not in html]
    assert not missing, missing
    for name in ("gimpx.terms.base.Term.residual", "gimpx.materials.base.Material.update"):
        assert f'id="{name}"' in html, name


def test_a_broken_internal_link_fails_the_build(tmp_path):
    source = tmp_path / "docs"
    shutil.copytree(ROOT / "docs", source, ignore=shutil.ignore_patterns("_build", "demos"))
    (source / "conf.py").write_text((source / "conf.py").read_text().replace(
        'ROOT = HERE.parent', f'ROOT = __import__("pathlib").Path({str(ROOT)!r})'))
    page = source / "scenes.md"
    page.write_text(page.read_text() + "\nSee [the missing page](no_such_page.md).\n")
    done = build(source, tmp_path / "html")
    assert done.returncode != 0
    assert "no_such_page" in done.stderr


def test_demo_cells_start_at_the_top_level():
    """jupytext cuts a script at every ``# %%``: a marker inside a function would cut the
    function in two and the notebook could not run cell by cell."""
    for demo in sorted((ROOT / "demos").glob("*.py")):
        indented = [n for n, line in enumerate(demo.read_text().splitlines(), 1)
                    if line.lstrip().startswith("# %%") and line != line.lstrip()]
        assert not indented, f"{demo.name}: cell markers inside a block at lines {indented}"


def test_every_demo_opens_as_a_notebook(tmp_path):
    from gimpx.cli import main

    for demo in sorted((ROOT / "demos").glob("*.py")):
        if demo.name.startswith("_"):
            continue
        target = tmp_path / f"{demo.stem}.ipynb"
        assert main(["demo", demo.stem, "--notebook", str(target)]) == 0
        notebook = json.loads(target.read_text())
        assert notebook["cells"] and notebook["metadata"]["kernelspec"]["name"] == "python3"
        assert any(c["cell_type"] == "markdown" for c in notebook["cells"])


def public_callables():
    """(name, object) of every public class, its public methods and every public function."""
    import inspect

    for name in gimpx.__all__:
        obj = getattr(gimpx, name)
        if not isinstance(obj, type):
            yield name, obj
            continue
        yield name, obj
        for member, value in vars(obj).items():
            if member.startswith("_"):
                continue
            attribute = getattr(obj, member)
            if callable(value) or isinstance(value, classmethod | staticmethod):
                if inspect.isfunction(attribute) or inspect.ismethod(attribute):
                    yield f"{name}.{member}", attribute


def test_public_docstrings_are_google_style():
    """Every public class documents its arguments (Args:) or fields (Attributes:), every
    public function and method with parameters its Args: (the API reference is made of
    them)."""
    import inspect

    missing = []
    for name, obj in public_callables():
        doc = inspect.getdoc(obj) or ""
        if isinstance(obj, type):
            has_init = "__init__" in vars(obj) or hasattr(obj, "__dataclass_fields__")
            if has_init and inspect.signature(obj).parameters and not (
                    "Args:" in doc or "Attributes:" in doc):
                missing.append(name)
            continue
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
        if params and "Args:" not in doc:
            missing.append(name)
    assert not missing, missing
