"""The package's layering: no import from a higher layer, no import cycle, no private imports.

Every module of ``basis_bench`` is parsed with :mod:`ast` (nothing is imported): every
``import`` and ``from ... import`` counts, at module level, inside functions and under
``if TYPE_CHECKING:``, with relative imports resolved. ``from package import name`` counts as an
import of ``package.name`` where that is a module. Each module belongs to the layer of its
top-level package (subpackages inherit it; the package root ``basis_bench/__init__.py``, which
registers the envs, is in the envs layer). A module may import its own layer or lower ones, and
only where no cycle forms, between modules or between top-level packages.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "basis_bench"

LAYERS = (
    {"tasks", "budgets", "io", "version", "provenance", "arguments", "progress"},
    {"envs"},
    {"rollouts"},
    {"experts", "metrics"},
    {"reoptimise"},
    {"demos"},
    {"agents"},
    {"harness"},
    {"perf", "cli"},
)
"""Lowest first."""

ROOT_LAYER = 1
"""The layer of ``basis_bench`` itself (its ``__init__`` imports envs, tasks and version)."""

# Named exceptions: imports of another module's private names. {(importer, imported): why}
PRIVATE_IMPORT_EXCEPTIONS = {
    # envs/fast_road: one engine split across files along its banners; its helpers are private to
    # the package (nothing outside it imports them).
    ("basis_bench.envs.fast_road.frame", "basis_bench.envs.fast_road.geometry"): "fast_road",
    ("basis_bench.envs.fast_road.frame", "basis_bench.envs.fast_road.stock_classes"): "fast_road",
    ("basis_bench.envs.fast_road.road", "basis_bench.envs.fast_road.frame"): "fast_road",
    ("basis_bench.envs.fast_road.road", "basis_bench.envs.fast_road.geometry"): "fast_road",
    ("basis_bench.envs.fast_road.road", "basis_bench.envs.fast_road.stock_classes"): "fast_road",
}

# Named exceptions: module-level import cycles.
CYCLE_EXCEPTIONS = {
    # envs/fast_road: road imports frame, and frame imports road under TYPE_CHECKING.
    frozenset({"basis_bench.envs.fast_road.frame", "basis_bench.envs.fast_road.road"}),
}


def _modules() -> dict[str, Path]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _target(name: str) -> str:
    """The module of the package that ``import name`` runs last (``a.b.c`` -> ``a.b`` when
    ``c`` is an attribute)."""
    while name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _imports(module: str, path: Path) -> list[tuple[str, str | None, int]]:
    """``(imported module, imported name or None, line)`` of every import of the package."""
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE.name:
                    found.append((_target(alias.name), None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = module.split(".") if is_package else module.split(".")[:-1]
                here = here[: len(here) - node.level + 1]
                base = ".".join(here + ([base] if base else []))
            if base.split(".")[0] != PACKAGE.name:
                continue
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                if submodule in MODULES:
                    found.append((submodule, None, node.lineno))
                else:
                    found.append((_target(base), alias.name, node.lineno))
    return found


IMPORTS = {module: _imports(module, path) for module, path in MODULES.items()}


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return ROOT_LAYER
    for index, members in enumerate(LAYERS):
        if parts[1] in members:
            return index
    raise AssertionError(f"{module} is in no layer; add {parts[1]!r} to LAYERS")


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(component)
    return components


def test_every_module_has_a_layer():
    for module in MODULES:
        _layer(module)


def test_no_import_from_a_higher_layer():
    upward = [
        f"{module}:{line} imports {target} (layer {_layer(target)} > {_layer(module)})"
        for module, imports in IMPORTS.items()
        for target, _, line in imports
        if _layer(target) > _layer(module)
    ]
    assert upward == []


def test_no_import_cycle_between_modules():
    graph = {m: {t for t, _, _ in imports if t != m} for m, imports in IMPORTS.items()}
    cycles = [sorted(c) for c in _cycles(graph) if frozenset(c) not in CYCLE_EXCEPTIONS]
    assert cycles == []


def test_no_import_cycle_between_packages():
    graph = defaultdict(set)
    for module, imports in IMPORTS.items():
        for target, _, _ in imports:
            a, b = module.split(".")[:2], target.split(".")[:2]
            if a != b:
                graph[".".join(a)].add(".".join(b))
    assert [sorted(c) for c in _cycles(dict(graph))] == []


def test_no_private_name_imported_from_another_module():
    private = []
    for module, imports in IMPORTS.items():
        for target, name, line in imports:
            if target == module or (module, target) in PRIVATE_IMPORT_EXCEPTIONS:
                continue
            if name is not None and _is_private(name):
                private.append(f"{module}:{line} imports {target}.{name}")
            # a private module (``metrics._checks``) is its own package's business
            parts = target.split(".")
            for depth, part in enumerate(parts):
                owner = ".".join(parts[:depth])
                if _is_private(part) and module != owner and not module.startswith(owner + "."):
                    private.append(f"{module}:{line} imports the private module {target}")
    assert private == []


def test_the_checker_sees_local_and_relative_imports(tmp_path):
    """The parser's own check: a function-local import and a relative one are found."""
    path = tmp_path / "__init__.py"
    path.write_text(
        "def f():\n    from basis_bench.harness import data\n"
        "from .records import read_json\nfrom . import spec\n"
    )
    found = _imports("basis_bench.harness", path)
    assert ("basis_bench.harness.data", None, 2) in found
    assert ("basis_bench.harness.records", "read_json", 3) in found
    assert ("basis_bench.harness.spec", None, 4) in found
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
