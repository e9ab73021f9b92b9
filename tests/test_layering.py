"""The packages depend one way: sacrifice_env <- baselines <- train <- experiments.

Read from the source with ``ast``, so that every import counts: at module level, inside
functions, and under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("sacrifice_env", "baselines", "train", "experiments")


def _modules() -> dict[str, Path]:
    found = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that ``name`` imports (a ``from pkg import sub`` names the
    submodule when there is one)."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                       for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _graph() -> nx.DiGraph:
    modules = _modules()
    graph = nx.DiGraph()
    for name, path in modules.items():
        graph.add_node(name)
        graph.add_edges_from((name, target) for target in _imports(name, path, modules))
    return graph


def test_the_import_reader_sees_relative_lazy_and_type_checking_imports():
    graph = _graph()
    assert ("sacrifice_env.core", "sacrifice_env.models") in graph.edges  # from .models import
    assert ("sacrifice_env.models", "sacrifice_env.state") in graph.edges  # under TYPE_CHECKING
    assert ("sacrifice_env.config", "sacrifice_env.trajectories") in graph.edges  # in a function
    assert ("experiments.cli", "train.mappo") in graph.edges  # absolute, in a function


@pytest.mark.parametrize("layer", LAYERS)
def test_each_layer_imports_only_the_layers_below_it(layer):
    above = LAYERS[LAYERS.index(layer) + 1:]
    wrong = sorted((a, b) for a, b in _graph().edges
                   if a.split(".")[0] == layer and b.split(".")[0] in above)
    assert not wrong, f"{layer} imports from above it: {wrong}"


def test_no_module_imports_itself_through_others():
    cycles = list(nx.simple_cycles(_graph()))
    assert not cycles, cycles
