"""The import graph of ``imfo_runtime``: no circles, no private reach-ins, justified late imports.

A standard-library ``ast`` walk over every ``.py`` file in ``imfo_runtime/`` collects each
``import`` / ``from ... import`` (at module level, under ``if TYPE_CHECKING:``, and inside
functions), resolves relative imports, and follows package ``__init__`` re-exports to the module
that defines the name, so ``from imfo_runtime.learning import GPLVM`` counts as an edge to
``imfo_runtime.learning.gplvm.model`` rather than to the package. Three rules (issue 27, item 2;
``/work/shared/design/architecture.md``, "Who may import whom"):

1. no import circle (a strongly connected component of more than one module, or a module that
   imports itself);
2. no ``_private`` name imported (or read as ``module._name``) from another project module;
3. a project import inside a function only with a comment on that line or the line above that
   says why (a heavy optional dependency kept off an import path).
"""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "imfo_runtime"

# Comments that are pragmas, not reasons.
_PRAGMA = re.compile(r"^\s*(noqa\b.*|type:\s*ignore.*|pragma:.*|pyright:.*|fmt:.*)$")


@dataclasses.dataclass(frozen=True)
class Edge:
    """One project import: ``importer`` needs ``target`` (a module) at ``path:line``."""

    importer: str
    target: str
    line: int
    in_function: bool
    type_checking: bool
    names: tuple[str, ...]


@dataclasses.dataclass
class Graph:
    """What the checker found in one package tree."""

    modules: dict[str, Path]
    edges: list[Edge]
    private: list[str]
    unexplained_late: list[str]
    late_total: int

    def cycles(self) -> list[list[str]]:
        """The import circles: strongly connected components with more than one module."""
        adjacency: dict[str, set[str]] = {name: set() for name in self.modules}
        for edge in self.edges:
            if edge.target != edge.importer:
                adjacency[edge.importer].add(edge.target)
        return [sorted(component) for component in _strongly_connected(adjacency) if len(component) > 1]


def _strongly_connected(adjacency: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative (the graph is small, but recursion depth is not ours to pick)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    for root in sorted(adjacency):
        if root in index:
            continue
        work = [(root, iter(sorted(adjacency[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(adjacency[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                components.append(component)
    return components


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _walk_imports(tree: ast.Module) -> list[tuple[ast.Import | ast.ImportFrom, bool, bool]]:
    """Every import node with (in a function?, under ``if TYPE_CHECKING``?)."""
    found: list[tuple[ast.Import | ast.ImportFrom, bool, bool]] = []

    def visit(node: ast.AST, in_function: bool, type_checking: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child, in_function, type_checking))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, True, type_checking)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for statement in child.body:
                    visit(ast.Module(body=[statement], type_ignores=[]), in_function, True)
                for statement in child.orelse:
                    visit(ast.Module(body=[statement], type_ignores=[]), in_function, type_checking)
            else:
                visit(child, in_function, type_checking)

    visit(tree, False, False)
    return found


def _absolute(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` names (relative imports resolved)."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _comment_reason(lines: list[str], line: int) -> bool:
    """Whether line ``line`` (1-based) or the one above carries a comment that is not a pragma."""
    for number in (line, line - 1):
        if number < 1:
            continue
        text = lines[number - 1]
        if "#" not in text:
            continue
        comment = text.split("#", 1)[1].strip()
        if number == line - 1 and not text.lstrip().startswith("#"):
            continue  # the line above counts only when it is a comment of its own
        if comment and not _PRAGMA.match(comment) and len(comment.split()) >= 3:
            return True
    return False


def build_graph(root: Path, package: str) -> Graph:
    """Parse every module under ``root/package`` and collect its project imports.

    Args:
        root: the directory holding the package folder.
        package: the top-level package name (``imfo_runtime``).

    Returns:
        The modules, the resolved edges and the rule findings (private names, unexplained
        function-level imports).
    """
    modules = {_module_name(root, path): path for path in sorted((root / package).rglob("*.py"))}
    packages = {name for name, path in modules.items() if path.name == "__init__.py"}
    trees = {name: ast.parse(path.read_text(), filename=str(path)) for name, path in modules.items()}

    # Names a module (mostly a package ``__init__``) re-exports: name -> (source module, its name).
    reexports: dict[str, dict[str, tuple[str, str]]] = {name: {} for name in modules}
    for name, tree in trees.items():
        for node, in_function, _ in _walk_imports(tree):
            if in_function or not isinstance(node, ast.ImportFrom):
                continue
            source = _absolute(name, name in packages, node)
            if source in modules:
                for alias in node.names:
                    reexports[name][alias.asname or alias.name] = (source, alias.name)

    def owner(module: str, attribute: str) -> str:
        """The module that defines ``module.attribute`` (following re-exports to their source)."""
        seen: set[tuple[str, str]] = set()
        while (module, attribute) not in seen:
            seen.add((module, attribute))
            if f"{module}.{attribute}" in modules:
                return f"{module}.{attribute}"
            entry = reexports[module].get(attribute)
            if entry is None:
                return module
            module, attribute = entry
        return module

    edges: list[Edge] = []
    private: list[str] = []
    unexplained: list[str] = []
    late_total = 0
    for name, tree in trees.items():
        path = modules[name]
        lines = path.read_text().splitlines()
        where = f"{path.relative_to(root)}"
        module_aliases: dict[str, str] = {}
        for node, in_function, type_checking in _walk_imports(tree):
            targets: list[tuple[str, tuple[str, ...]]] = []
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] != package:
                        continue
                    targets.append((alias.name, ()))
                    module_aliases[alias.asname or alias.name] = alias.name
            else:
                source = _absolute(name, name in packages, node)
                if source.split(".")[0] != package:
                    continue
                for alias in node.names:
                    target = owner(source, alias.name) if source in modules else source
                    targets.append((target, (alias.name,)))
                    if source in modules and source not in packages and target != source:
                        # a name re-exported by a plain module still runs that module first
                        targets.append((source, (alias.name,)))
                    if f"{source}.{alias.name}" in modules:
                        module_aliases[alias.asname or alias.name] = f"{source}.{alias.name}"
                    if alias.name.startswith("_") and not alias.name.startswith("__") and target != name:
                        private.append(f"{where}:{node.lineno}: {alias.name} from {source}")
            if not targets:
                continue
            if in_function:
                late_total += 1
                if not _comment_reason(lines, node.lineno):
                    unexplained.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
            for target, names in targets:
                if target in modules:
                    edges.append(Edge(name, target, node.lineno, in_function, type_checking, names))
        # ``module._name`` read through an imported module object.
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name)
                and node.value.id in module_aliases
                and module_aliases[node.value.id] != name
            ):
                private.append(f"{where}:{node.lineno}: {node.attr} from {module_aliases[node.value.id]}")
    return Graph(modules=modules, edges=edges, private=private, unexplained_late=unexplained, late_total=late_total)


@pytest.fixture(scope="module")
def graph() -> Graph:
    """The import graph of the real package."""
    return build_graph(ROOT, PACKAGE)


def test_no_import_circles(graph: Graph) -> None:
    """No strongly connected component of modules, counting imports inside functions too."""
    cycles = graph.cycles()
    assert cycles == [], "import circles:\n" + "\n".join(" <-> ".join(cycle) for cycle in cycles)


def test_no_private_cross_module_imports(graph: Graph) -> None:
    """No ``_name`` imported from (or read off) another project module."""
    private = graph.private
    assert private == [], "private names imported across modules:\n" + "\n".join(private)


def test_function_level_imports_say_why(graph: Graph) -> None:
    """A project import inside a function carries a comment (that line or the one above) saying why."""
    late = graph.unexplained_late
    assert late == [], "function-level project imports without a reason:\n" + "\n".join(late)


# "Who may import whom" (/work/shared/design/architecture.md): package -> the project packages it
# must not import (imports inside functions and under TYPE_CHECKING count too). The root-level
# modules (errors, formulas, precision, atomic, ...) are open to every package.
FORBIDDEN_IMPORTS = {
    "timing": {"demos", "robot", "learning", "execution", "runtime", "cli", "fleet"},
    "demos": {"learning", "timing", "execution", "runtime", "cli", "fleet"},
    "robot": {"learning", "timing", "execution", "runtime", "cli", "fleet"},
    "learning": {"timing", "execution", "runtime", "cli", "fleet"},
    "execution": {"runtime", "cli"},
}
# Root-level modules everyone may import: they import nothing of the project but each other.
PURE_ROOT_MODULES = {"errors", "formulas", "precision", "atomic", "duration_search"}


def _package_of(graph: Graph, module: str) -> str:
    """The top-level package a module belongs to, or "root" for a module file at the top."""
    parts = module.split(".")
    at_top = len(parts) == 2 and graph.modules[module].name != "__init__.py"
    return "root" if len(parts) == 1 or at_top else parts[1]


def layering_violations(graph: Graph) -> list[str]:
    """Edges that break :data:`FORBIDDEN_IMPORTS`, or a pure root module importing a package."""
    found = set()
    for edge in graph.edges:
        source, target = _package_of(graph, edge.importer), _package_of(graph, edge.target)
        pure = source == "root" and edge.importer.split(".")[-1] in PURE_ROOT_MODULES
        target_pure = target == "root" and edge.target.split(".")[-1] in PURE_ROOT_MODULES
        if target in FORBIDDEN_IMPORTS.get(source, ()) or (pure and not target_pure):
            found.add(f"{edge.importer} -> {edge.target} (line {edge.line})")
    return sorted(found)


def test_layers_follow_the_architecture(graph: Graph) -> None:
    """timing imports nothing of the project; demos/robot know no learning; execution no runtime."""
    assert layering_violations(graph) == []


def test_nothing_in_the_package_imports_workbench() -> None:
    """``workbench/`` uses ``imfo_runtime``, never the other way round."""
    offenders = []
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        for node, _, _ in _walk_imports(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            if any(name.split(".")[0] == "workbench" for name in names) and not getattr(node, "level", 0):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []


def test_graph_sees_the_whole_package(graph: Graph) -> None:
    """The walk finds the package's modules and real edges (a broken walk would pass vacuously)."""
    assert f"{PACKAGE}.learning.gplvm.model" in graph.modules
    assert len(graph.modules) > 100
    assert len(graph.edges) > 200


# ---------------------------------------------------------------------------------------------
# The checker itself, on a tiny synthetic package: it must catch what it is there to catch.


def _write(root: Path, files: dict[str, str]) -> None:
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_checker_finds_a_circle_hidden_in_a_function_and_a_reexport(tmp_path: Path) -> None:
    """``a`` imports ``b`` at module level; ``b`` imports ``a``'s name via the package, in a function."""
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "from pkg.a import thing\n__all__ = ['thing']\n",
            "pkg/a.py": "from pkg import b\n\ndef thing():\n    return b\n",
            "pkg/b.py": "def use():\n    # kept late: heavy optional dependency\n    from pkg import thing\n    return thing\n",
            "pkg/c.py": "from . import b\n",
        },
    )
    found = build_graph(tmp_path, "pkg")
    assert found.cycles() == [["pkg.a", "pkg.b"]]
    assert found.unexplained_late == []
    assert found.late_total == 1


def test_checker_finds_a_relative_circle(tmp_path: Path) -> None:
    """Relative imports (``from .x import y``, ``from .. import z``) resolve to modules."""
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/sub/__init__.py": "",
            "pkg/sub/x.py": "from ..y import f\n",
            "pkg/y.py": "from .sub import x\ndef f():\n    return x\n",
        },
    )
    assert build_graph(tmp_path, "pkg").cycles() == [["pkg.sub.x", "pkg.y"]]


def test_checker_finds_a_circle_through_a_plain_module_reexport(tmp_path: Path) -> None:
    """A name a plain module re-exports still runs that module: the circle Python hits."""
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/types.py": "class Request:\n    pass\n",
            "pkg/methods.py": "from pkg.types import Request\nfrom pkg import extra\n",
            "pkg/extra.py": "from pkg.methods import Request\n",
        },
    )
    assert build_graph(tmp_path, "pkg").cycles() == [["pkg.extra", "pkg.methods"]]


def test_checker_finds_private_imports_and_reads(tmp_path: Path) -> None:
    """``from m import _p`` and ``m._p`` both count; dunders and own names do not."""
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/m.py": "_p = 1\n__version__ = '1'\n",
            "pkg/n.py": "from pkg.m import _p, __version__\nfrom pkg import m\nx = m._p + m.__dict__.__len__()\n",
        },
    )
    private = build_graph(tmp_path, "pkg").private
    assert private == ["pkg/n.py:1: _p from pkg.m", "pkg/n.py:3: _p from pkg.m"]


def test_checker_wants_a_reason_for_late_imports(tmp_path: Path) -> None:
    """A function-level project import with no comment, or only a pragma, is a finding."""
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/m.py": "X = 1\n",
            "pkg/n.py": (
                "def f():\n    from pkg.m import X\n    return X\n"
                "def g():\n    from pkg.m import X  # noqa: PLC0415\n    return X\n"
                "def h():\n    import json\n    from pkg.m import X  # mujoco is heavy and optional here\n    return X\n"
            ),
        },
    )
    found = build_graph(tmp_path, "pkg")
    assert found.unexplained_late == [
        "pkg/n.py:2: from pkg.m import X",
        "pkg/n.py:5: from pkg.m import X",
    ]
    assert found.cycles() == []


def test_checker_finds_a_layering_break(tmp_path: Path) -> None:
    """A timing module reaching into robot, inside a function, is a violation."""
    _write(
        tmp_path,
        {
            "imfo_runtime/__init__.py": "",
            "imfo_runtime/robot/__init__.py": "",
            "imfo_runtime/robot/jaco.py": "HOME = 0\n",
            "imfo_runtime/timing/__init__.py": "",
            "imfo_runtime/timing/planner.py": "def f():\n    from imfo_runtime.robot.jaco import HOME\n    return HOME\n",
            "imfo_runtime/formulas.py": "from imfo_runtime.errors import X\n",
            "imfo_runtime/errors.py": "X = 1\n",
        },
    )
    assert layering_violations(build_graph(tmp_path, "imfo_runtime")) == [
        "imfo_runtime.timing.planner -> imfo_runtime.robot.jaco (line 2)"
    ]
