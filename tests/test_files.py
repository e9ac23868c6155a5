"""gimpx.files: atomic writes and the JSON-lines dump, and no import cycle io <-> checkpoint."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import gimpx.io
from gimpx.files import atomic_write, dumps_lines

PACKAGE = Path(__file__).resolve().parents[1] / "gimpx"


def imported_modules(path: Path) -> set[str]:
    """Every gimpx module a source file imports, also inside functions."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.startswith("gimpx")}


def test_checkpoint_does_not_import_io_and_files_imports_no_gimpx():
    assert not any(n == "gimpx.io" or n.startswith("gimpx.io.")
                   for n in imported_modules(PACKAGE / "checkpoint.py"))
    assert imported_modules(PACKAGE / "files.py") == set()


def test_dumps_lines_one_key_and_one_record_per_line_and_old_import_works():
    data = {"a": 1, "steps": [{"k": 1}, {"k": 2}], "b": [1, 2]}
    text = dumps_lines(data)
    assert json.loads(text) == data
    assert text.splitlines() == ['{', ' "a": 1,', ' "steps": [', '  {"k": 1},', '  {"k": 2}',
                                 ' ],', ' "b": [1, 2]', '}']
    assert gimpx.io.dumps_lines is dumps_lines


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    atomic_write(target, b"new", durable=True)
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]
