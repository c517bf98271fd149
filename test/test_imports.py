"""The import graph of the package code: no circles, and the floors are kept.

The graph is read from the source with :mod:`ast` (no module is imported), so it holds every
import a module can make: module level, under ``TYPE_CHECKING`` and inside functions. A node
is a module (``fjr_robot.urdf``; a package is its ``__init__``); importing ``a.b.c`` also
runs ``a`` and ``a.b``, so an edge goes to each of them as well.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass
from graphlib import CycleError, TopologicalSorter
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Packages the controller side must never reach, by any chain of imports.
PLANT_FREE = ('fjr_controller', 'fjr_hardware')


@dataclass(frozen=True)
class Edge:
    """One import: ``source`` imports ``target`` at ``path:line``."""

    source: str
    target: str
    path: str
    line: int


def package_modules(root: Path) -> dict[str, Path]:
    """Every module of the top-level ``fjr_*`` packages under ``root``, by dotted name."""
    modules: dict[str, Path] = {}
    for init in sorted(root.glob('fjr_*/__init__.py')):
        for path in sorted(init.parent.rglob('*.py')):
            parts = path.relative_to(root).with_suffix('').parts
            if parts[-1] == '__init__':
                parts = parts[:-1]
            modules['.'.join(parts)] = path
    return modules


def _with_packages(name: str, modules: dict[str, Path]) -> Iterable[str]:
    """``name`` and each package above it that is one of ``modules``."""
    parts = name.split('.')
    for i in range(1, len(parts) + 1):
        prefix = '.'.join(parts[:i])
        if prefix in modules:
            yield prefix


def import_edges(root: Path) -> list[Edge]:
    """Every import of a package module by a package module under ``root``."""
    modules = package_modules(root)
    edges: list[Edge] = []
    for source, path in modules.items():
        is_package = path.name == '__init__.py'
        package = source if is_package else source.rpartition('.')[0]
        rel = str(path.relative_to(root))
        for node in ast.walk(ast.parse(path.read_text(), filename=rel)):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ''
                if node.level:
                    anchor = package.split('.')
                    anchor = anchor[:len(anchor) - (node.level - 1)]
                    base = '.'.join(anchor + ([base] if base else []))
                # `from a.b import c` imports the module a.b.c when there is one.
                targets = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in modules
                           else base for alias in node.names]
            for target in targets:
                edges.extend(Edge(source, t, rel, node.lineno)
                             for t in _with_packages(target, modules) if t != source)
    return edges


def graph_of(edges: Iterable[Edge]) -> dict[str, set[str]]:
    """The graph as ``{module: modules it imports}``."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.source, set()).add(e.target)
        graph.setdefault(e.target, set())
    return graph


def find_cycle(edges: list[Edge]) -> list[Edge]:
    """The imports of one circle of the graph, or ``[]`` when there is none."""
    try:
        TopologicalSorter(graph_of(edges)).prepare()
    except CycleError as err:
        # args[1] lists the modules of the circle, the first one repeated at the end.
        ring = err.args[1]
        at = {(e.source, e.target): e for e in edges}
        # TopologicalSorter's graph maps a node to its predecessors: the ring runs backwards.
        return [at[(b, a)] for a, b in zip(ring, ring[1:])][::-1]
    return []


def describe(chain: Iterable[Edge]) -> str:
    """One line per import of ``chain``."""
    return '\n'.join(f'  {e.source} -> {e.target}  ({e.path}:{e.line})' for e in chain)


def chain_between(edges: list[Edge], start: str, prefix: str) -> list[Edge]:
    """The shortest chain of imports from ``start`` to a module of package ``prefix``."""
    out: dict[str, list[Edge]] = {}
    for e in edges:
        out.setdefault(e.source, []).append(e)
    seen, frontier = {start}, [[e] for e in out.get(start, [])]
    while frontier:
        following = []
        for chain in frontier:
            target = chain[-1].target
            if target == prefix or target.startswith(prefix + '.'):
                return chain
            if target not in seen:
                seen.add(target)
                following.extend(chain + [e] for e in out.get(target, []))
        frontier = following
    return []


EDGES = import_edges(ROOT)


def test_the_graph_covers_every_package():
    sources = {e.source.partition('.')[0] for e in EDGES}
    assert {'fjr_plant', 'fjr_controller', 'fjr_msgs_py', 'fjr_bringup'} <= sources
    assert {p.parent.name for p in ROOT.glob('fjr_*/__init__.py')} == {
        m.partition('.')[0] for m in package_modules(ROOT)}


def test_package_code_has_no_import_circle():
    cycle = find_cycle(EDGES)
    assert not cycle, 'an import circle:\n' + describe(cycle)


@pytest.mark.parametrize('package', PLANT_FREE)
def test_controller_side_never_reaches_the_plant_statically(package):
    for module in package_modules(ROOT):
        if module.partition('.')[0] == package:
            chain = chain_between(EDGES, module, 'fjr_plant')
            assert not chain, f'{module} reaches fjr_plant:\n' + describe(chain)


def test_controller_side_never_imports_the_plant():
    # at run time too: an import made by name (importlib) escapes the graph above
    code = ('import sys, fjr_controller.node, fjr_controller.trajectory_node, '
            'fjr_controller.law, fjr_controller.trajectory, fjr_hardware.interface; '
            'bad = [m for m in sys.modules if m.startswith("fjr_plant")]; '
            'print(bad); sys.exit(1 if bad else 0)')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _plant(tmp_path: Path, files: dict[str, str]) -> list[Edge]:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return import_edges(tmp_path)


def test_a_planted_circle_is_found_and_named(tmp_path):
    edges = _plant(tmp_path, {
        'fjr_a/__init__.py': '',
        'fjr_a/low.py': 'def f():\n    from . import high\n',  # function level, relative
        'fjr_a/high.py': 'from fjr_a.mid import x\n',
        'fjr_a/mid.py': 'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n'
                        '    import fjr_a.low\n',
        'fjr_b/__init__.py': 'import fjr_a.low\n',
    })
    cycle = find_cycle(edges)
    assert {(e.source, e.target) for e in cycle} == {
        ('fjr_a.low', 'fjr_a.high'), ('fjr_a.high', 'fjr_a.mid'), ('fjr_a.mid', 'fjr_a.low')}
    assert all(a.target == b.source for a, b in zip(cycle, cycle[1:] + cycle[:1]))
    assert 'fjr_a/low.py:2' in describe(cycle)
    assert find_cycle([e for e in edges if e.source != 'fjr_a.mid']) == []


def test_a_planted_plant_import_is_found(tmp_path):
    edges = _plant(tmp_path, {
        'fjr_plant/__init__.py': '',
        'fjr_plant/core.py': '',
        'fjr_msgs_py/__init__.py': '',
        'fjr_msgs_py/util.py': 'def f():\n    from fjr_plant import core\n',
        'fjr_controller/__init__.py': '',
        'fjr_controller/law.py': 'from fjr_msgs_py.util import f\n',
    })
    chain = chain_between(edges, 'fjr_controller.law', 'fjr_plant')
    assert [e.target for e in chain][-1].startswith('fjr_plant')
    assert chain[0].source == 'fjr_controller.law'
