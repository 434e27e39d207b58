"""The project's import graph: core/ and addon/ have no import cycle, counting the imports made
inside functions too (a lazy import only hides a cycle until it runs) and the readers the format
registry imports by name, and every bench module imports on its own in a fresh interpreter."""

from __future__ import annotations

import ast
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "addon")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules that ``name`` imports anywhere in its source."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            # "from pkg import mod" imports the module pkg.mod; "from mod import name" imports mod
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        found.update(t for t in targets if t in known and t != name)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports_of(name, path, set(modules)) for name, path in modules.items()}


def registry_edges() -> set[str]:
    """The reader modules core/io/registry.py imports by name (importlib, which the source walk
    cannot see)."""
    from core.io.registry import READERS

    return {f"core.io.{reader.module}" for reader in READERS}


def test_no_import_cycle():
    graph = import_graph()
    assert "core.io.sidecar" in registry_edges()
    graph["core.io.registry"] |= registry_edges()
    assert "core.bench.failures" in graph and graph["core.bench.stability"]  # the walk found the modules
    try:
        TopologicalSorter(graph).prepare()
    except CycleError as e:
        pytest.fail(f"import cycle: {' -> '.join(e.args[1])}")


def test_cycle_check_finds_a_cycle(tmp_path, monkeypatch):
    """The check itself: two modules importing each other, one lazily, are a cycle."""
    package = tmp_path / "core"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from .b import thing\n")
    (package / "b.py").write_text("def thing():\n    from . import a\n    return a\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    graph = import_graph()
    assert graph["core.a"] == {"core.b"} and graph["core.b"] == {"core.a"}
    with pytest.raises(CycleError):
        TopologicalSorter(graph).prepare()


BENCH_MODULES = sorted(name for name in project_modules() if name.startswith("core.bench"))


@pytest.mark.parametrize("module", BENCH_MODULES)
def test_bench_module_imports_alone(module):
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
