"""The layering rules of docs/architecture.md, checked on the real import graph (``ast`` over the source files, every
import counted, deferred ones inside functions included): ``sim/`` imports neither ``envs`` nor ``planners``, nothing
in ``mani_assembly`` imports ``planners``, ``leaderboard`` or ``baselines`` (the offline planner and the tools sit
above the runtime), and the subpackages of ``mani_assembly`` import each other in no cycle.

``python tests/test_import_graph.py`` prints the graph between packages as the Mermaid diagram of
docs/architecture.md."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("mani_assembly", "planners")
DRAWN = (*PACKAGES, "leaderboard", "baselines")  # the diagram also shows the two packages on top

KNOWN_CYCLES: set[frozenset[str]] = set()
"""Subpackage cycles allowed while they are being removed (none now: the envs <-> evaluation one went when the
protocol module moved to ``mani_assembly/protocol.py``); the test below fails once an entry is no longer needed."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    return {_module_name(p): p for pkg in packages for p in sorted((REPO / pkg).rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules that ``name`` imports: ``from a.b import c`` names ``a.b.c`` where that is a module, else
    ``a.b``; relative imports are resolved against the module's package."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out.update(t for t in targets if t.split(".")[0] in DRAWN)
    return out


def read_graph(packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the project modules it imports, over the source files of ``packages``."""
    modules = _modules(packages)
    return {name: _imports(name, path, set(modules)) for name, path in modules.items()}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return read_graph()


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _offending(graph: dict[str, set[str]], importer: str, forbidden: tuple[str, ...]) -> list[str]:
    return sorted(
        f"{src} imports {dst}"
        for src, targets in graph.items()
        if _within(src, importer)
        for dst in targets
        if any(_within(dst, f) for f in forbidden)
    )


def test_the_graph_is_read(graph):
    assert "mani_assembly.plans.steps" in graph["mani_assembly.sim.fixtures"]
    assert "planners.motions" in graph["planners.pipeline"]


def test_the_planner_and_the_simulator_share_one_collision_geometry(graph):
    """The FCL collision of the planner's search and motions is ``mani_assembly.geometry.collide``, the module the
    simulator's fixture checks use too; the planner holds no collision module of its own."""
    collide = "mani_assembly.geometry.collide"
    assert collide in graph["mani_assembly.sim.fixtures"]
    assert any(collide in targets for src, targets in graph.items() if _within(src, "planners"))
    assert not [m for m in graph if _within(m, "planners") and m.rpartition(".")[2] == "collide"]


def test_sim_imports_neither_envs_nor_planners(graph):
    assert not _offending(graph, "mani_assembly.sim", ("mani_assembly.envs", "planners"))


def test_mani_assembly_imports_neither_planners_nor_the_tools_above_it(graph):
    assert not _offending(graph, "mani_assembly", ("planners", "leaderboard", "baselines"))


def _subpackage(module: str) -> str | None:
    """``mani_assembly.envs.insertion.core`` -> ``envs``; a top-level module is its own unit (``frames``)."""
    parts = module.split(".")
    return parts[1] if parts[0] == "mani_assembly" and len(parts) > 1 else None


def _cycles(edges: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one member (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(frozenset(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _between(graph: dict[str, set[str]], unit) -> dict[str, set[str]]:
    """The graph between the units ``unit`` maps modules to (None: left out), self-loops dropped."""
    edges: dict[str, set[str]] = {}
    for src, targets in graph.items():
        a = unit(src)
        for dst in targets:
            b = unit(dst)
            if a and b and a != b:
                edges.setdefault(a, set()).add(b)
    return edges


def test_no_cycles_between_mani_assembly_subpackages(graph):
    cycles = set(_cycles(_between(graph, _subpackage)))
    new = sorted(map(sorted, cycles - KNOWN_CYCLES))
    assert not new, f"new import cycles between subpackages: {new}"
    gone = KNOWN_CYCLES - cycles
    assert not gone, f"the cycles {sorted(map(sorted, gone))} are gone: remove them from KNOWN_CYCLES"


def test_no_cycles_between_modules(graph):
    assert not _cycles(graph)


def _drawn_unit(module: str) -> str | None:
    """A subpackage or top-level module of ``mani_assembly``, or a whole other package; the bare package is left out."""
    parts = module.split(".")
    if parts[0] != "mani_assembly":
        return parts[0]
    return parts[1] if len(parts) > 1 else None


def mermaid(graph: dict[str, set[str]]) -> str:
    """The graph between packages as a Mermaid flowchart, drawn top-down: an arrow ``a --> b`` is "a imports b".
    An arrow that a longer path already implies is left out (a cycle counts as one node for that); the arrows inside
    a cycle are dashed."""
    edges = _between(graph, _drawn_unit)
    units = sorted({*edges, *(w for ws in edges.values() for w in ws)})
    component = {u: frozenset([u]) for u in units}
    for cycle in _cycles(edges):
        component.update({u: cycle for u in cycle})
    between = {(component[a], component[b]) for a in edges for b in edges[a] if component[a] != component[b]}
    after: dict[frozenset, set[frozenset]] = {}
    for c, d in between:
        after.setdefault(c, set()).add(d)

    def implied(c: frozenset, d: frozenset) -> bool:
        seen, todo = set(), [w for w in after.get(c, ()) if w != d]
        while todo:
            v = todo.pop()
            if v == d:
                return True
            if v not in seen:
                seen.add(v)
                todo += after.get(v, ())
        return False

    lines = ["flowchart TD", "  subgraph mani_assembly"]
    lines += [f"    {u}" for u in units if u not in DRAWN]
    lines.append("  end")
    for a in sorted(edges):
        for b in sorted(edges[a]):
            c, d = component[a], component[b]
            if c == d:
                lines.append(f"  {a} -.-> {b}")
            elif not implied(c, d):
                lines.append(f"  {a} --> {b}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(mermaid(read_graph(DRAWN)))
