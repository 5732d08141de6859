"""The fleet package's shape: its face, its imports, and TrayRun's one-shot rule (issue 27)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from imfo_runtime.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "imfo_runtime"
FLEET = PACKAGE / "fleet"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, tuple[str, ...], bool]]:
    """(module, names, inside a function) of every absolute ``imfo_runtime`` import in ``path``."""
    tree = ast.parse(path.read_text())
    nested = {id(node) for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef)
              for node in ast.walk(fn)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("imfo_runtime"):
            out.append((node.module, tuple(a.name for a in node.names), id(node) in nested))
        elif isinstance(node, ast.Import):
            out += [(a.name, (), id(node) in nested) for a in node.names
                    if a.name.startswith("imfo_runtime")]
    return out


def _fleet_graph() -> dict[str, set[str]]:
    """Fleet module -> the fleet modules it imports (module level or in a function)."""
    modules = {_module_name(p): p for p in FLEET.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        targets = set()
        for module, names, _ in _imports(path):
            for candidate in (module, *(f"{module}.{n}" for n in names)):
                if candidate in modules and candidate != name:
                    targets.add(candidate)
        graph[name] = targets
    return graph


def test_the_face_gives_every_name_it_lists():
    import imfo_runtime.fleet as fleet

    assert len(fleet.__all__) == len(set(fleet.__all__)) == 38
    for name in fleet.__all__:
        assert getattr(fleet, name) is not None, name
    assert fleet.TrayRun.__module__ == "imfo_runtime.fleet.tray_run"
    assert fleet.fleet_layout(2, "sides")[1].name == "r1"
    with pytest.raises(AttributeError, match="has no attribute 'fill_tray'"):
        fleet.fill_tray  # noqa: B018 (the old function is gone)


def test_the_process_side_starts_without_mujoco():
    """``fleet.nodes`` imports ``fleet.planner`` (so ``fleet/__init__``) but not MuJoCo/SciPy."""
    code = ("import sys, imfo_runtime.fleet.nodes.launch, imfo_runtime.fleet.nodes.planner_process; "
            "print(sorted(m for m in ('mujoco', 'scipy', 'imfo_runtime.execution') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_fleet_imports_have_no_circle_and_no_private_name():
    graph = _fleet_graph()
    assert "imfo_runtime.fleet.planner" in graph and graph["imfo_runtime.fleet.planner"] == set()

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph[start]:
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    assert [m for m in graph if reaches(m, m, {m})] == []
    private = [(path.name, module, name) for path in FLEET.rglob("*.py")
               for module, names, _ in _imports(path) for name in names if name.startswith("_")]
    assert private == []


def test_nothing_below_the_fleet_imports_it_and_no_fleet_module_is_left_elsewhere():
    below = ("execution", "robot", "runtime", "timing", "learning", "demos")
    users = [(str(path.relative_to(ROOT)), module) for area in below
             for path in (PACKAGE / area).rglob("*.py")
             for module, _, _ in _imports(path) if module.startswith("imfo_runtime.fleet")]
    assert users == []
    stray = sorted(str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*fleet*.py")
                   if FLEET not in p.parents)
    assert stray == ["imfo_runtime/cli/fleet.py"]  # the thin CLI module only


def test_fleet_function_level_imports_say_why():
    """A project import inside a fleet function keeps a heavy dependency off an import path and
    says so in a comment just above it."""
    for path in FLEET.rglob("*.py"):
        lines = path.read_text().splitlines()
        tree = ast.parse("\n".join(lines))
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("imfo_runtime"):
                    k, comment = node.lineno - 2, []
                    while lines[k].strip().startswith("#"):  # the comment block just above
                        comment.insert(0, lines[k].strip())
                        k -= 1
                    assert "not at the top" in " ".join(comment), f"{path.name}:{node.lineno}"


def test_tray_run_checks_drop_and_fills_its_tray_once():
    from imfo_runtime.fleet import FleetCell, TrayRun, fleet_bases, plan_fleet

    cell = FleetCell(fleet_bases(2))
    with pytest.raises(InputError, match=r"drop 'r9': 1 is not a robot of \['r0', 'r1'\]"):
        TrayRun(cell, ("bowl",), deadline=10.0, reproducer=None, durations=None, drop={"r9": 1})
    with pytest.raises(InputError, match=r"drop 'r0': -1 is not a robot"):
        TrayRun(cell, ("bowl",), deadline=10.0, reproducer=None, durations=None, drop={"r0": -1})
    # an empty plan: no robot has work, so the run ends at once with the bowl not placed
    run = TrayRun(cell, ("bowl",), deadline=10.0, reproducer=None, durations=None,
                  plan=plan_fleet([], deadline=10.0), reset=False, drop={"r0": 0})
    result = run.run()
    assert not result.success and result.failure == "not placed: bowl"
    assert run.result is result and result.placed == {"r0": [], "r1": []}
    with pytest.raises(InputError, match="filled its tray already; make a new one"):
        run.run()
