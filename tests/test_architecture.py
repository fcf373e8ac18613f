"""The architecture as a test: the import contracts of ``pyproject.toml`` (``[tool.importlinter]``,
see docs/ARCHITECTURE.md) hold, and no module of ``mie_core``, ``shader_nodes`` or
``blender_addon`` takes part in an import cycle. Static analysis (grimp reads the sources; every
import counts, also those inside functions); nothing is imported, no bpy needed."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

grimp = pytest.importorskip("grimp")
pytest.importorskip("importlinter")


def _lint(config: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on ``config`` for this checkout (not an installed copy)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(config)!r}, no_cache=True))")
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)


def test_import_contracts_hold():
    result = _lint(ROOT / "pyproject.toml")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "BROKEN" not in result.stdout and "KEPT" in result.stdout


def test_a_broken_contract_fails(tmp_path):
    # The checker really looks at our code: forbidding an import that exists must fail.
    config = tmp_path / "broken.toml"
    config.write_text('[tool.importlinter]\nroot_packages = ["mie_core"]\n\n'
                      '[[tool.importlinter.contracts]]\nname = "broken on purpose"\n'
                      'type = "forbidden"\nsource_modules = ["mie_core.ephemeris.sun_earth"]\n'
                      'forbidden_modules = ["mie_core.errors"]\n')
    result = _lint(config)
    assert result.returncode != 0 and "BROKEN" in result.stdout, result.stdout + result.stderr


def _cycles(package: str) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan) of the import
    graph of ``package``, plus modules that import themselves."""
    sys.path.insert(0, str(ROOT))
    try:
        graph = grimp.build_graph(package, include_external_packages=False, cache_dir=None)
    finally:
        sys.path.remove(str(ROOT))
    modules = sorted(graph.modules)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.find_modules_directly_imported_by(v):
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(modules) + 100))
    try:
        for m in modules:
            if m not in index:
                visit(m)
    finally:
        sys.setrecursionlimit(limit)
    return found


@pytest.mark.parametrize("package", ["mie_core", "shader_nodes", "blender_addon"])
def test_no_import_cycles(package):
    assert _cycles(package) == []
