"""The import graph of the package code: no circles, and the floors are kept.

Each package imports only the packages below it (:data:`LAYERS`), holds at most
:data:`MAX_PACKAGE_LINES` lines (physical lines of its modules, the generated ``*_gen.py``
parameter structs not counted: ``python -m fjr_params.gen`` writes them), and the
controller side never reaches the plant.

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
#: What the controller side must not know: the plant, and the robot's parameters and
#: description that it is built from (fjr_robot held them as part of fjr_plant once).
PLANT_PACKAGES = ('fjr_plant', 'fjr_robot')

#: The floors of the package code: each package and the packages it may import directly,
#: the ground floor first. A package imports only what stands below it; none of this table's
#: sets may hold a package listed after it (checked), so the packages form no circle.
LAYERS: dict[str, frozenset[str]] = {
    # one declaration per parameter (ParamSpec) and the generator of the typed structs
    'fjr_params': frozenset(),
    # the topic contract, CDR, exit codes: the ground floor of the messages
    'fjr_msgs_py': frozenset({'fjr_params'}),
    # Numba tooling: lazily compiled kernels, the upkeep of their caches (a ground floor too)
    'fjr_jit': frozenset(),
    # a process's real-time set-up (scheduling, CPU affinity), its per-period trace, and
    # the thresholds a real-time run is judged on (declared with ParamSpecs)
    'fjr_rt': frozenset({'fjr_params', 'fjr_msgs_py'}),
    # floor 0.5, the rclpy helpers: QoS and diagnostics, declaring ParamSpecs, spinning,
    # the node launcher
    'fjr_ros': frozenset({'fjr_params', 'fjr_msgs_py', 'fjr_rt'}),
    # the robot: parameter declaration and typed parameters, URDF, kinematics, rigid-body
    # dynamics, sensors
    'fjr_robot': frozenset({'fjr_jit', 'fjr_rt', 'fjr_params', 'fjr_msgs_py'}),
    # the hardware interface of the controller manager
    'fjr_hardware': frozenset({'fjr_jit', 'fjr_params', 'fjr_msgs_py', 'fjr_ros'}),
    # the control laws, trajectories and their nodes: never the plant (PLANT_FREE)
    'fjr_controller': frozenset(
        {'fjr_jit', 'fjr_params', 'fjr_msgs_py', 'fjr_ros', 'fjr_hardware'}
    ),
    # the simulated plant: model, integrator, its node and its hardware plugin
    'fjr_plant': frozenset(
        {'fjr_jit', 'fjr_rt', 'fjr_params', 'fjr_msgs_py', 'fjr_ros', 'fjr_robot', 'fjr_hardware'}
    ),
    # the controller manager (it knows the plant's divergence error, fjr_robot's)
    'fjr_manager': frozenset(
        {
            'fjr_jit',
            'fjr_rt',
            'fjr_params',
            'fjr_msgs_py',
            'fjr_ros',
            'fjr_robot',
            'fjr_hardware',
            'fjr_controller',
            'fjr_plant',
        }
    ),
    # the bag format: write, read, recover, /tf
    'fjr_bag': frozenset({'fjr_jit', 'fjr_params', 'fjr_msgs_py', 'fjr_ros', 'fjr_robot'}),
    # recording: the recorder node and its helpers
    'fjr_record': frozenset(
        {'fjr_jit', 'fjr_params', 'fjr_msgs_py', 'fjr_ros', 'fjr_robot', 'fjr_bag'}
    ),
}
#: The upper floors may import every package below them: each is given the whole table so far.
for _package in (
    'fjr_sim',  # scenarios, the offline simulator, metrics and claims
    'fjr_study',  # sweeps, tuning, readiness: studies of offline runs
    'fjr_report',  # reports, figures, comparisons and exports of recorded runs and studies
    'fjr_bringup',  # the `fjr` command and process management: the top floor
):
    LAYERS[_package] = frozenset(LAYERS)

#: No package holds more lines than this (its ``*.py`` but ``*_gen.py``, as ``wc -l``; counted
#: on the formatted code, ``make format``): a room a reader can see.
MAX_PACKAGE_LINES = 2500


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
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = '.'.join(anchor + ([base] if base else []))
                # `from a.b import c` imports the module a.b.c when there is one.
                targets = [
                    f'{base}.{alias.name}' if f'{base}.{alias.name}' in modules else base
                    for alias in node.names
                ]
            for target in targets:
                edges.extend(
                    Edge(source, t, rel, node.lineno)
                    for t in _with_packages(target, modules)
                    if t != source
                )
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


def layer_violations(edges: Iterable[Edge], layers: dict[str, frozenset[str]]) -> list[Edge]:
    """The imports of one package by another that ``layers`` does not allow."""
    bad = []
    for e in edges:
        source, target = e.source.partition('.')[0], e.target.partition('.')[0]
        if source != target and target not in layers.get(source, frozenset()):
            bad.append(e)
    return bad


def package_lines(root: Path) -> dict[str, int]:
    """Lines of each top-level ``fjr_*`` package under ``root`` (``*_gen.py`` not counted)."""
    lines: dict[str, int] = {}
    for init in sorted(root.glob('fjr_*/__init__.py')):
        lines[init.parent.name] = sum(
            path.read_bytes().count(b'\n')
            for path in init.parent.rglob('*.py')
            if not path.name.endswith('_gen.py')
        )
    return lines


EDGES = import_edges(ROOT)


def test_the_graph_covers_every_package():
    sources = {e.source.partition('.')[0] for e in EDGES}
    assert {'fjr_plant', 'fjr_controller', 'fjr_msgs_py', 'fjr_bringup'} <= sources
    assert {p.parent.name for p in ROOT.glob('fjr_*/__init__.py')} == {
        m.partition('.')[0] for m in package_modules(ROOT)
    }


def test_package_code_has_no_import_circle():
    cycle = find_cycle(EDGES)
    assert not cycle, 'an import circle:\n' + describe(cycle)


def test_every_package_has_its_floor():
    assert set(LAYERS) == {p.parent.name for p in ROOT.glob('fjr_*/__init__.py')}


def test_the_floors_form_no_circle():
    order = list(LAYERS)
    for i, (package, below) in enumerate(LAYERS.items()):
        above = below - set(order[:i])
        assert not above, f'{package} may import {sorted(above)}, which stand above it'


def test_each_package_imports_only_the_floors_below_it():
    bad = layer_violations(EDGES, LAYERS)
    assert not bad, 'imports running the wrong way (see LAYERS):\n' + describe(bad)


@pytest.mark.parametrize('package', sorted(LAYERS))
def test_no_package_exceeds_the_line_budget(package):
    lines = package_lines(ROOT)[package]
    assert lines <= MAX_PACKAGE_LINES, (
        f'{package} holds {lines} lines (> {MAX_PACKAGE_LINES}): split it by concern'
    )


@pytest.mark.parametrize('package', PLANT_FREE)
@pytest.mark.parametrize('plant', PLANT_PACKAGES)
def test_controller_side_never_reaches_the_plant_statically(package, plant):
    for module in package_modules(ROOT):
        if module.partition('.')[0] == package:
            chain = chain_between(EDGES, module, plant)
            assert not chain, f'{module} reaches {plant}:\n' + describe(chain)


def test_controller_side_never_imports_the_plant():
    # at run time too: an import made by name (importlib) escapes the graph above
    code = (
        'import sys, fjr_controller.node, fjr_controller.trajectory_node, '
        'fjr_controller.law, fjr_controller.trajectory, fjr_hardware.interface; '
        f'bad = [m for m in sys.modules if m.startswith({PLANT_PACKAGES!r})]; '
        'print(bad); sys.exit(1 if bad else 0)'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _plant(tmp_path: Path, files: dict[str, str]) -> list[Edge]:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return import_edges(tmp_path)


def test_a_planted_circle_is_found_and_named(tmp_path):
    edges = _plant(
        tmp_path,
        {
            'fjr_a/__init__.py': '',
            'fjr_a/low.py': 'def f():\n    from . import high\n',  # function level, relative
            'fjr_a/high.py': 'from fjr_a.mid import x\n',
            'fjr_a/mid.py': 'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n'
            '    import fjr_a.low\n',
            'fjr_b/__init__.py': 'import fjr_a.low\n',
        },
    )
    cycle = find_cycle(edges)
    assert {(e.source, e.target) for e in cycle} == {
        ('fjr_a.low', 'fjr_a.high'),
        ('fjr_a.high', 'fjr_a.mid'),
        ('fjr_a.mid', 'fjr_a.low'),
    }
    assert all(a.target == b.source for a, b in zip(cycle, cycle[1:] + cycle[:1]))
    assert 'fjr_a/low.py:2' in describe(cycle)
    assert find_cycle([e for e in edges if e.source != 'fjr_a.mid']) == []


def test_a_planted_plant_import_is_found(tmp_path):
    edges = _plant(
        tmp_path,
        {
            'fjr_plant/__init__.py': '',
            'fjr_plant/core.py': '',
            'fjr_msgs_py/__init__.py': '',
            'fjr_msgs_py/util.py': 'def f():\n    from fjr_plant import core\n',
            'fjr_controller/__init__.py': '',
            'fjr_controller/law.py': 'from fjr_msgs_py.util import f\n',
        },
    )
    chain = chain_between(edges, 'fjr_controller.law', 'fjr_plant')
    assert [e.target for e in chain][-1].startswith('fjr_plant')
    assert chain[0].source == 'fjr_controller.law'


def test_a_planted_wrong_way_import_and_a_big_package_are_found(tmp_path):
    edges = _plant(
        tmp_path,
        {
            'fjr_low/__init__.py': '',
            'fjr_low/util.py': 'def f():\n    from fjr_top.cli import main\n',  # runs back up
            'fjr_top/__init__.py': '',
            'fjr_top/cli.py': 'from fjr_low.util import f\n' + 'x = 1\n' * 20,
            'fjr_top/cli_gen.py': 'x = 1\n' * 99,  # generated: not counted
        },
    )
    layers = {'fjr_low': frozenset(), 'fjr_top': frozenset({'fjr_low'})}
    bad = layer_violations(edges, layers)
    assert [(e.source, e.target) for e in bad] == [
        ('fjr_low.util', 'fjr_top'),
        ('fjr_low.util', 'fjr_top.cli'),
    ]
    assert 'fjr_low/util.py:2' in describe(bad)
    assert layer_violations([e for e in edges if e.source != 'fjr_low.util'], layers) == []
    assert package_lines(tmp_path) == {'fjr_low': 2, 'fjr_top': 21}
