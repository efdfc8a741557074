"""The import rules of ``docs/architecture.md``, checked on the source.

Every ``import`` in ``mavswarm/`` and ``sim/`` is read with :mod:`ast`, including those under
``if TYPE_CHECKING:`` and inside functions (a cycle hidden behind a local import is still a
cycle a reader has to untangle). A module belongs to one layer (:data:`LAYERS`, the first prefix
that matches); :data:`ALLOWED` says which layers each may import. A new top-level module fails
:func:`test_every_module_has_a_layer` until it is placed in a layer here and in the doc.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mavswarm", "sim")

# (module prefix, layer), first match wins; keep in step with docs/architecture.md
LAYERS: tuple[tuple[str, str], ...] = (
    ("mavswarm.aio", "foundation"),
    ("mavswarm.errors", "foundation"),
    ("mavswarm.files", "foundation"),
    ("mavswarm.geo", "foundation"),
    ("mavswarm.ports", "foundation"),
    ("mavswarm.scenario", "foundation"),
    ("mavswarm.mavlink", "protocol"),
    ("mavswarm.planning.cli", "application"),
    ("mavswarm.assign.cli", "application"),
    ("mavswarm.planning", "algorithms"),
    ("mavswarm.assign", "algorithms"),
    ("mavswarm.routing", "algorithms"),
    ("mavswarm.missions", "missions"),
    ("mavswarm.qgcplan", "missions"),
    ("mavswarm.mission_plan", "missions"),
    ("mavswarm.onboard", "application"),
    ("mavswarm.mission_cli", "application"),
    ("mavswarm.cli", "application"),
    ("mavswarm.__main__", "application"),
    ("mavswarm", "foundation"),  # the package's own __init__
    ("sim", "sim"),
)

ALLOWED: dict[str, frozenset[str]] = {
    "foundation": frozenset({"foundation"}),
    "protocol": frozenset({"foundation", "protocol"}),
    "algorithms": frozenset({"foundation", "algorithms"}),
    "missions": frozenset({"foundation", "protocol", "algorithms", "missions"}),
    "application": frozenset({"foundation", "protocol", "algorithms", "missions", "application"}),
    "sim": frozenset({"foundation", "protocol", "sim"}),
}


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module an import of ``name`` loads (the longest known prefix), if any."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> Iterator[tuple[str, int]]:
    """(imported name as written, line) for every import statement in a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                yield f"{target}.{alias.name}", node.lineno
            yield target, node.lineno


def _graph() -> dict[str, dict[str, int]]:
    """module -> {project module it imports: first line}."""
    graph: dict[str, dict[str, int]] = {}
    for module, path in MODULES.items():
        deps: dict[str, int] = {}
        for name, line in _imports(module, path):
            target = _resolve(name)
            if target is not None and target != module:
                deps.setdefault(target, line)
        graph[module] = deps
    return graph


GRAPH = _graph()


def layer_of(module: str) -> str | None:
    for prefix, layer in LAYERS:
        if module == prefix or module.startswith(prefix + "."):
            return layer
    return None


def test_every_module_has_a_layer() -> None:
    assert MODULES, "no modules found"
    missing = sorted(m for m in MODULES if layer_of(m) is None)
    assert not missing, f"place these modules in a layer (docs/architecture.md): {missing}"


def test_layers_import_only_what_they_may() -> None:
    bad = []
    for module, deps in GRAPH.items():
        mine = layer_of(module)
        assert mine is not None
        for target, line in deps.items():
            theirs = layer_of(target)
            if theirs not in ALLOWED[mine]:
                bad.append(
                    f"{MODULES[module].relative_to(ROOT)}:{line}: {module} ({mine}) "
                    f"imports {target} ({theirs})"
                )
    assert not bad, "\n".join(bad)


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work: list[tuple[str, Iterator[str]]] = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_cycle_finder_finds_a_cycle() -> None:
    toy = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}
    assert _cycles(toy) == [["a", "b", "c"]]
    assert _cycles({"a": {"b": 1}, "b": {}}) == []


def test_no_import_cycles() -> None:
    cycles = _cycles(GRAPH)
    assert not cycles, "import cycles (each line one cycle):\n" + "\n".join(
        " <-> ".join(c) for c in cycles
    )


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("mavswarm")))
def test_library_avoids_mavutil(module: str) -> None:
    """The library uses pymavlink's generated codec only; ``mavutil`` is for peers in tests."""
    names = [name for name, _ in _imports(module, MODULES[module])]
    assert not any(n == "pymavlink.mavutil" or n.startswith("pymavlink.mavutil.") for n in names)


def test_the_bridge_loads_without_torch() -> None:
    """The onboard loop and the take-over rule run on a companion computer without PyTorch:
    importing them must not load it (learned policies are imported only when asked for)."""
    code = (
        "import sys; import mavswarm.onboard.loop, mavswarm.onboard.takeover, "
        "mavswarm.onboard.fly, mavswarm.mission_cli; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert out.stdout.strip() == "False"
