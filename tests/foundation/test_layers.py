"""md3d's import graph, read from the sources (ast): no import circles between modules and no import from a
lower layer into a higher one. The layer order below is the architecture page's (docs/architecture.md)."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2] / "md3d"

# Lowest first. A module belongs to the layer of the longest prefix that names it; a module may import from
# its own layer and the layers below. Every import counts: top-level, inside functions and under
# TYPE_CHECKING (a type is a dependency too).
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("foundation", ("md3d", "md3d.errors", "md3d.geometry", "md3d.tracks", "md3d.io", "md3d.utils")),
    ("drawing", ("md3d.viz",)),
    ("metrics", ("md3d.eval.metrics",)),  # pure functions of arrays: training's validation and evaluation
    ("planning and latent editing", ("md3d.planning", "md3d.latent_edit")),
    ("episodes", ("md3d.data", "md3d.data.episodes")),  # the episode schema and shards
    # The curation runner, its source protocol and filter vocabulary, the Bridge readers (no perception).
    ("curation runner and Bridge readers", ("md3d.data.curation",)),
    ("the synthetic world", ("md3d.data.synthetic",)),  # planned with md3d.planning, curated by the runner
    ("the DataModule", ("md3d.data.loading",)),
    ("perception", ("md3d.perception",)),
    ("curation", ("md3d.data.curation.labelling", "md3d.viz.curation")),
    ("models", ("md3d.models",)),
    ("evaluation", ("md3d.eval",)),
    ("pipeline", ("md3d.pipeline",)),
    ("app", ("md3d.app",)),
]


def modules() -> dict[str, Path]:
    """Every md3d module by dotted name (a package by its `__init__`)."""
    found = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The md3d modules `name` imports: `from a.b import c` is module a.b.c when that is a module, else a.b."""

    def resolve(dotted: str) -> str | None:
        while dotted and dotted not in known:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str | None] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(resolve(a.name) for a in node.names if a.name.split(".")[0] == "md3d")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] != "md3d":
                continue
            for alias in node.names:
                full = f"{source}.{alias.name}"
                found.add(full if full in known else resolve(source))
    found.discard(None)
    found.discard(name)
    return found  # type: ignore[return-value]


@functools.cache
def graph() -> dict[str, set[str]]:
    """Module -> the md3d modules it imports (read once per test session)."""
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def layer(name: str) -> int:
    best, rank = -1, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank >= 0, f"{name} is in no layer: add it to LAYERS"
    return rank


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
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
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_the_walk_sees_md3d():
    edges = graph()
    assert {"md3d.planning.planner", "md3d.perception.scene", "md3d.pipeline.stages"} <= edges.keys()
    assert "md3d.planning.grid" in edges["md3d.planning"]  # the package re-exports it
    assert "md3d.perception.plane" in edges["md3d.perception.occupancy"]


def test_every_module_has_a_layer():
    for name in graph():
        layer(name)


def test_no_import_circles():
    assert cycles(graph()) == []


def test_no_upward_imports():
    edges = graph()
    upward = sorted(f"{a} ({LAYERS[layer(a)][0]}) -> {b} ({LAYERS[layer(b)][0]})"
                    for a, targets in edges.items() for b in targets if layer(b) > layer(a))
    assert upward == []


@pytest.mark.parametrize("edges, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
    ({"a": {"b"}, "b": set()}, []),
])
def test_cycles_finds_circles(edges, expected):
    assert cycles(edges) == expected
