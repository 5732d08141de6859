"""The tree is what the README's layout section says: tests/ mirrors the packages.

Every folder of tests/ is a subpackage of ``imfo_runtime`` (or ``workbench``, ``bench``), every
subpackage has its folder, test file names are unique (pytest's default import mode puts each
test's folder on ``sys.path``, so two ``test_x.py`` would collide), and the README names each
subpackage, each ``bench/`` script and each tests/ folder.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
OUTSIDE_THE_PACKAGE = {"workbench", "bench"}


def _subpackages() -> set[str]:
    return {p.parent.name for p in (ROOT / "imfo_runtime").glob("*/__init__.py")}


def _test_folders() -> set[str]:
    return {p.name for p in TESTS.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))}


def _layout_section() -> str:
    text = (ROOT / "README.md").read_text()
    return text[text.index("## Layout"):text.index("Import rules:")]


def test_every_test_folder_is_a_package_and_every_package_has_one() -> None:
    folders, packages = _test_folders(), _subpackages()
    assert folders - packages - OUTSIDE_THE_PACKAGE == set()
    assert packages - folders == set()
    for folder in folders:
        assert list((TESTS / folder).glob("test_*.py")), f"tests/{folder}/ holds no test"


def test_top_level_tests_are_only_the_cross_cutting_ones() -> None:
    top = {p.stem.removeprefix("test_") for p in TESTS.glob("test_*.py")}
    modules = {p.stem for p in (ROOT / "imfo_runtime").glob("*.py")}
    cross_cutting = {"browser", "notebooks", "import_graph", "type_checks", "layout"}
    # a top-level test is of a top-level module (figures_demos tests figures_demos.py) or cross-cutting
    assert top - modules - cross_cutting == set()


def test_test_file_names_are_unique() -> None:
    names = [p.name for p in TESTS.rglob("test_*.py")]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)


def test_the_readme_layout_names_every_package_bench_and_test_folder() -> None:
    section = _layout_section()
    for package in _subpackages():
        assert re.search(rf"^\s+{package}/\s", section, re.M), f"imfo_runtime/{package}/"
    words = set(re.findall(r"[a-z_]+", section))
    for script in (ROOT / "bench").glob("*.py"):
        assert script.stem in words, f"bench/{script.name} not in the README's layout"
    for folder in _test_folders() - _subpackages():
        assert f"tests/{folder}/" in section, f"tests/{folder}/"
