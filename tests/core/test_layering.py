"""The package layering of ``service``, read from the import statements (``ast``, no import).

Three rules. No two top-level units of ``service`` (a subpackage such as
``service.monitor``, or a module such as ``service.records``) import each other, directly or
through others: a cycle means neither can be understood, tested or replaced alone. The pure
numerics (``service.physics``, ``service.dsp``) import none of the stateful packages, so
they stay functions of their arguments. The records the monitor hands the sinks
(``service.records``, ``service.input_health``) import no other unit at all. Imports under
``if TYPE_CHECKING:`` count too: they are dependencies of the types, and a cycle there is
still a cycle of concepts.
"""

from __future__ import annotations

import ast
from pathlib import Path

SERVICE = Path(__file__).resolve().parents[2] / "service"
PURE = ("physics", "dsp")
SHARED_RECORDS = ("records", "input_health")  # what the monitor hands the sinks
STATEFUL = ("canio", "monitor", "sinks", "commands", "diagnose", "report", "reproduce", "sim", "cli")


def _unit(module: str) -> str | None:
    """The top-level unit of ``service`` that a dotted module name belongs to."""
    parts = module.split(".")
    return parts[1] if parts[0] == "service" and len(parts) > 1 else None


def _module_name(path: Path) -> str:
    rel = path.relative_to(SERVICE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported(path: Path) -> set[str]:
    """Every ``service...`` module a file imports, relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                stem = ".".join([*base, node.module] if node.module else base)
            else:
                stem = node.module or ""
            out.add(stem)
            out.update(f"{stem}.{a.name}" for a in node.names)  # ``from service import records``
    return {m for m in out if m == "service" or m.startswith("service.")}


def _is_unit(name: str) -> bool:
    """A subpackage or module of ``service`` (not a name such as ``__version__``)."""
    return (SERVICE / name / "__init__.py").exists() or (SERVICE / f"{name}.py").exists()


def unit_graph() -> dict[str, set[str]]:
    """unit -> the other units it imports."""
    graph: dict[str, set[str]] = {}
    for path in SERVICE.rglob("*.py"):
        src = _unit(_module_name(path))
        if src is None:
            continue
        deps = graph.setdefault(src, set())
        for m in _imported(path):
            dst = _unit(m)
            if dst is not None and dst != src and _is_unit(dst):
                deps.add(dst)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each unit that lies on one (depth-first search)."""
    found: list[list[str]] = []
    done: set[str] = set()

    def visit(node: str, trail: list[str]) -> None:
        if node in trail:
            found.append([*trail[trail.index(node):], node])
            return
        if node in done:
            return
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, [*trail, node])
        done.add(node)

    for start in sorted(graph):
        visit(start, [])
    return found


def test_the_graph_sees_the_known_imports() -> None:
    graph = unit_graph()
    assert "sinks" in graph["monitor"]  # the pipeline hands its records to a Sink
    assert "records" in graph["sinks"]


def test_no_import_cycle_between_units_of_service() -> None:
    assert _cycles(unit_graph()) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]


def test_pure_numerics_import_no_stateful_package() -> None:
    graph = unit_graph()
    for pure in PURE:
        assert graph[pure] & set(STATEFUL) == set(), pure


def test_shared_records_import_no_other_unit() -> None:
    graph = unit_graph()
    for unit in SHARED_RECORDS:
        assert graph[unit] == set(), unit
