"""The shape of the package: no import cycles (imports inside functions counted), and a
load-step driver and Newton that name no physics."""

import ast
import inspect
from pathlib import Path

import gimpx
from gimpx.solver import driver, newton

PACKAGE = Path(gimpx.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """gimpx modules imported anywhere in the file (top level or inside functions); a
    ``from package import name`` counts the submodule when ``name`` is one."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        out |= {n for n in names if n in modules}
    return out


def import_graph() -> dict[str, set[str]]:
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules = set(files)
    graph = {}
    for name, path in files.items():
        targets = imports_of(path, modules)
        # importing a.b.c runs a/__init__ and a/b/__init__ first
        expanded = set()
        for t in targets:
            parts = t.split(".")
            expanded |= {".".join(parts[:k]) for k in range(2, len(parts) + 1)}
        graph[name] = {t for t in expanded if t in modules and t != name
                       and not name.startswith(t + ".")}  # a package's own parents
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_module_graph_has_no_cycle():
    graph = import_graph()
    assert "gimpx.solver.driver" in graph and "gimpx.terms.base" in graph
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


PHYSICS = ("gradient", "hermite", "multiplier", "kappa", "bbar", "hencky", "finite_strain",
           "plastic", "mises", "elastic", "ghost", "dirichlet", "gravity", "traction")


def test_driver_and_newton_name_no_physics():
    for module in (driver, newton):
        source = inspect.getsource(module).lower()
        named = [word for word in PHYSICS if word in source]
        assert not named, f"{module.__name__} names {named}"


def test_the_step_function_fits_on_one_screen():
    lines = inspect.getsource(driver.Solver._load_step).splitlines()
    assert len(lines) <= 50, len(lines)
