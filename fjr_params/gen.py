"""Generate the typed parameter structs of the nodes' spec lists (``python -m ...params_gen``).

Each entry of :data:`TARGETS` names a spec list (``module:NAME``), the class to generate
and the file to write; ``--check`` fails (exit 1) when a file is not current, and
``test/test_param_struct.py`` runs that check. A generated class has one field per
parameter (typed: ``bool``, ``int``, ``float``, ``str``, ``tuple[float, ...]``,
``tuple[str, ...]``; ``| None`` when optional; the declared default as the field's default)
and one frozen group class per dotted prefix, so mypy checks every
``p.lockstep.command_timeout_s``. A list that contains every spec of another target's list
(the guard's) derives from that target's class.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import importlib
import keyword
from pathlib import Path
import sys
from typing import Any

from fjr_params.spec import ParamSpec

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Target:
    """One struct to generate: class ``name`` from spec list ``specs`` into file ``path``."""

    name: str
    specs: str
    path: str


#: Every generated struct, base classes first (the guard's, which others contain).
TARGETS: tuple[Target, ...] = (
    Target('GuardParams', 'fjr_msgs_py.guard_params:GUARD_SPECS', 'fjr_msgs_py/guard_gen.py'),
    Target('PlantNodeParams', 'fjr_robot.node_params:PLANT_SPECS', 'fjr_robot/node_params_gen.py'),
    Target(
        'ControllerNodeParams',
        'fjr_msgs_py.controller_params:CONTROLLER_SPECS',
        'fjr_msgs_py/controller_params_gen.py',
    ),
    Target(
        'TrajectoryNodeParams',
        'fjr_msgs_py.trajectory_params:TRAJECTORY_SPECS',
        'fjr_msgs_py/controller_params_gen.py',
    ),
    Target(
        'ManagerNodeParams',
        'fjr_manager.node_params:MANAGER_SPECS',
        'fjr_manager/node_params_gen.py',
    ),
    Target(
        'TopicBridgeParams',
        'fjr_hardware.topic_bridge_params:TOPIC_BRIDGE_SPECS',
        'fjr_hardware/topic_bridge_gen.py',
    ),
    Target(
        'MockParams', 'fjr_hardware.plugin_params:MOCK_SPECS', 'fjr_hardware/plugin_params_gen.py'
    ),
    Target(
        'FaultyParams',
        'fjr_hardware.plugin_params:FAULTY_SPECS',
        'fjr_hardware/plugin_params_gen.py',
    ),
    Target(
        'RecorderNodeParams',
        'fjr_record.recorder_params:RECORDER_SPECS',
        'fjr_record/recorder_params_gen.py',
    ),
)

_TYPES = {
    'bool': 'bool',
    'int': 'int',
    'double': 'float',
    'string': 'str',
    'double_array': 'tuple[float, ...]',
    'string_array': 'tuple[str, ...]',
}


def _load(ref: str) -> list[ParamSpec]:
    module, _, attr = ref.partition(':')
    specs: list[ParamSpec] = getattr(importlib.import_module(module), attr)
    return specs


def _camel(parts: list[str]) -> str:
    return ''.join(w.capitalize() for p in parts for w in p.split('_'))


def _default(spec: ParamSpec) -> str:
    if spec.default is None:
        return ' = None' if spec.optional else ''
    value: Any = spec.default
    if isinstance(value, list):
        value = tuple(float(v) if spec.type == 'double_array' else v for v in value)
    elif spec.type == 'double':
        value = float(value)
    return f' = {value!r}'


def _tree(specs: list[ParamSpec]) -> dict[str, Any]:
    """Nested ``{part: subtree or spec}`` of the dotted names."""
    tree: dict[str, Any] = {}
    for s in specs:
        *parents, leaf = s.name.split('.')
        for part in (*parents, leaf):
            if not part.isidentifier() or keyword.iskeyword(part):
                raise ValueError(f'{s.name}: {part!r} is not a Python identifier')
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
            if isinstance(node, ParamSpec):
                raise ValueError(f'{s.name}: {part} is a parameter and a group')
        if leaf in node:
            raise ValueError(f'{s.name}: declared twice (or a group of that name)')
        node[leaf] = s
    return tree


def _class(
    name: str,
    base: str,
    doc: str,
    tree: dict[str, Any],
    path: list[str],
    out: list[str],
    specs_ref: str | None = None,
) -> None:
    """Append the classes of ``tree`` (groups first) to ``out``."""
    groups = {k: v for k, v in tree.items() if isinstance(v, dict)}
    for key, sub in groups.items():
        _class(
            name + _camel([key]),
            'ParamGroup',
            f'The ``{".".join([*path, key])}.*`` parameters.',
            sub,
            [*path, key],
            out,
        )
    lines = [
        '',
        '',
        '@dataclass(frozen=True, kw_only=True)',
        f'class {name}({base}):',
        f'    """{doc}"""',
        '',
    ]
    if specs_ref is not None:
        lines.append(f'    SPECS: ClassVar[tuple[ParamSpec, ...]] = tuple({specs_ref})')
    if groups:
        lines.append('    _GROUPS: ClassVar[dict[str, type[ParamGroup]]] = {')
        if specs_ref is not None:
            lines.append(f'        **{base}._GROUPS,')
        lines += [f"        '{k}': {name}{_camel([k])}," for k in groups]
        lines.append('    }')
    if specs_ref is not None or groups:
        lines.append('')
    for key, v in tree.items():
        if isinstance(v, dict):
            lines.append(f'    {key}: {name}{_camel([key])}')
        else:
            typ = _TYPES[v.type] + (' | None' if v.optional and v.default is None else '')
            lines.append(f'    {key}: {typ}{_default(v)}')
    if lines[-1] == '':
        lines.pop()
    out.extend(lines)


def render(path: str, targets: list[Target]) -> str:
    """The source text of generated file ``path`` holding ``targets``."""
    imports: set[str] = set()
    body: list[str] = []
    for t in targets:
        specs = _load(t.specs)
        base = 'ParamStruct'
        own = specs
        for other in TARGETS:
            if other is t or other.specs == t.specs:
                continue
            inner = _load(other.specs)
            if (
                inner
                and all(any(s is o for s in specs) for o in inner)
                and len(inner) < len(specs)
            ):
                base = other.name
                own = [s for s in specs if not any(s is o for o in inner)]
                if other.path != path:
                    imports.add(f'from {_module(other.path)} import {other.name}')
                break
        module, _, attr = t.specs.partition(':')
        imports.add(f'from {module} import {attr}')
        _class(
            t.name,
            base,
            f'The parameters of ``{attr}`` (typed, frozen).',
            _tree(own),
            [],
            body,
            specs_ref=attr,
        )
    text = '\n'.join(body)
    used = [n for n in ('ParamGroup', 'ParamSpec', 'ParamStruct') if f'{n}' in text]
    imports.add(f'from fjr_params.spec import {", ".join(used)}')
    head = [
        f'"""Typed parameter structs ({", ".join(t.name for t in targets)}).',
        '',
        'GENERATED by ``python -m fjr_params.gen`` from the ParamSpec lists: do not edit.',
        '"""',
        '',
        'from __future__ import annotations',
        '',
        'from dataclasses import dataclass',
        'from typing import ClassVar',
        '',
        *sorted(imports, key=str.lower),
    ]
    return '\n'.join(head + body) + '\n'


def _module(path: str) -> str:
    return path.removesuffix('.py').replace('/', '.')


def outputs() -> dict[str, str]:
    """``{path relative to the checkout: source text}`` of every generated file."""
    paths: dict[str, list[Target]] = {}
    for t in TARGETS:
        paths.setdefault(t.path, []).append(t)
    return {path: render(path, ts) for path, ts in paths.items()}


def main(argv: list[str] | None = None) -> int:
    """Write (or ``--check``) the generated struct files."""
    ap = argparse.ArgumentParser(
        prog='python -m fjr_params.gen',
        description="Generate the typed parameter structs of the nodes' ParamSpec lists.",
    )
    ap.add_argument(
        '--check',
        action='store_true',
        help='write nothing; exit 1 if a generated file is not current',
    )
    args = ap.parse_args(argv)
    stale = []
    for path, text in outputs().items():
        file = ROOT / path
        if file.is_file() and file.read_text() == text:
            continue
        stale.append(path)
        if not args.check:
            file.write_text(text)
    for path in stale:
        print(f'{"stale" if args.check else "wrote"}: {path}')
    return 1 if stale and args.check else 0


if __name__ == '__main__':
    sys.exit(main())
