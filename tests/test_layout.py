"""The house rules of issue 16, checked on the source tree so they cannot silently erode.

- every module of the four packages lists its public names in ``__all__``, and each name exists;
- every exception class the packages define derives from the project's one base, ``NnmpcError``;
- no function in ``src/`` is longer than 80 lines;
- the tests mirror the source tree: each ``tests/<pkg>/...`` folder names a real package or subpackage.
"""

from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

import pytest

from quad_common.errors import NnmpcError

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("quad_common", "quad_sim", "traj_gen", "nnmpc_controller")
MAX_FUNCTION_LINES = 80


def _modules() -> list[tuple[str, Path]]:
    out = []
    for pkg in PACKAGES:
        root = REPO / "src" / pkg
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__main__":
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


MODULES = _modules()


def test_the_tree_holds_the_expected_subpackages():
    names = {name for name, _ in MODULES}
    for sub in ("control", "controllers", "learning", "bags", "nodes", "analysis", "tools", "tools.cli"):
        assert f"nnmpc_controller.{sub}" in names


@pytest.mark.parametrize("name", [name for name, _ in MODULES])
def test_every_module_declares_its_public_names(name):
    module = importlib.import_module(name)
    exported = getattr(module, "__all__", None)
    assert isinstance(exported, (list, tuple)), f"{name} has no __all__"
    missing = [n for n in exported if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"


@pytest.mark.parametrize("name", [name for name, _ in MODULES])
def test_every_exception_of_the_project_derives_from_the_one_base(name):
    module = importlib.import_module(name)
    own = [
        obj
        for _, obj in inspect.getmembers(module, inspect.isclass)
        if obj.__module__ == name and issubclass(obj, BaseException)
    ]
    strays = [cls.__name__ for cls in own if not issubclass(cls, NnmpcError)]
    assert not strays, f"{name}: {strays} do not derive from quad_common.errors.NnmpcError"


def test_no_function_in_src_is_longer_than_80_lines():
    long = []
    for name, path in MODULES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{name}.{node.name}: {lines} lines")
    assert not long, long


def test_the_tests_mirror_the_source_tree():
    names = {name for name, _ in MODULES}
    # cross-cutting: fault injection, fuzzing, the soak; the Node client of the Foxglove WebSocket protocol
    helpers = {"robustness", "foxglove_client"}
    for folder in sorted(p for p in (REPO / "tests").rglob("*") if p.is_dir() and p.name != "__pycache__"):
        rel = folder.relative_to(REPO / "tests")
        if rel.parts[0] in helpers:
            continue
        assert ".".join(rel.parts) in names, f"tests/{rel} mirrors no package of src/"
