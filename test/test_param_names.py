"""Every parameter name is written once: in its ParamSpec declaration.

For every declared :class:`~fjr_params.spec.ParamSpec` name, the package source (not the
tests, the docs, the benches or the generated ``*_gen.py`` structs) is searched with
:mod:`ast` for a string literal equal to it; the only allowed one is the first argument of
the ``ParamSpec(...)`` call that declares it. Code reads a parameter as an attribute of the
node's typed struct (``p.lockstep.command_timeout_s``). Scenario files under ``config/`` are
data, not code.
"""

from __future__ import annotations

import ast
from pathlib import Path

from fjr_params.gen import TARGETS, _load

ROOT = Path(__file__).resolve().parents[1]
#: Spec lists that have no generated struct (yet) but whose names count as declared.
EXTRA_SPECS: tuple[str, ...] = ()

#: Modules that still name parameters by string, and why (each entry is a known debt: the
#: test fails when a name turns up anywhere else, and when an entry is no longer needed).
_RUN_INFO = (
    'keys of the run description (/fjr/run_info, docs/contract.md) and of '
    'metrics.json: a recorded format that reuses the names, not a parameter read'
)
_STUDY = "keys of a study's definition (study.json): a file format, not a parameter read"
ALLOWED: dict[str, tuple[frozenset[str], str]] = {
    **{
        path: (frozenset(names.split()), _RUN_INFO)
        for path, names in (
            ('fjr_bag/bag_read.py', 'joint_names control_period_s'),
            ('fjr_bag/bag_repair.py', 'joint_names'),
            ('fjr_sim/claims.py', 'u_max_v'),
            ('fjr_bringup/cli.py', 'duration_s controller'),
            ('fjr_report/compare.py', 'control_period_s duration_s'),
            ('fjr_report/figures.py', 'u_max_v control_period_s mode'),
            ('fjr_report/labels.py', 'control_period_s'),
            ('fjr_sim/metrics.py', 'u_max_v control_period_s duration_s mode controller'),
            ('fjr_sim/record.py', 'duration_s joint_names'),
            ('fjr_record/recording.py', 'control_period_s mode'),
            ('fjr_report/report.py', 'control_period_s controller'),
            ('fjr_report/run_report.py', 'mode'),
            (
                'fjr_sim/simulate.py',
                'joint_names control_period_s duration_s u_max_v kb_hat_v_s_per_rad',
            ),
        )
    },
    'fjr_study/sweep.py': (frozenset({'duration_s'}), _STUDY),
    'fjr_report/study_report.py': (frozenset({'duration_s'}), _STUDY),
    'fjr_study/tune.py': (frozenset({'duration_s'}), _STUDY),
    'fjr_report/tune_report.py': (frozenset({'controller'}), _STUDY),
    'fjr_manager/hosting.py': (
        frozenset({'robot_description'}),
        "a hardware class's attribute (getattr), not a parameter",
    ),
    'fjr_robot/params.py': (
        frozenset({'joint_names'}),
        "PlantParams' own field of that name (object.__setattr__)",
    ),
}


def declared_names() -> set[str]:
    return {s.name for ref in (*(t.specs for t in TARGETS), *EXTRA_SPECS) for s in _load(ref)}


def _sources(root: Path) -> list[Path]:
    files = [
        p
        for pkg in sorted(root.glob('fjr*/__init__.py'))
        for p in sorted(pkg.parent.rglob('*.py'))
    ]
    return [p for p in files if not p.name.endswith('_gen.py')]


def _declarations(tree: ast.AST) -> set[int]:
    """``id`` of each string constant that is the name argument of a ``ParamSpec`` call."""
    out = set()
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and getattr(node.func, 'id', None) == 'ParamSpec'
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            out.add(id(node.args[0]))
    return out


def _keys(tree: ast.AST) -> set[int]:
    """``id`` of each string constant used as a key: ``x['k']``, ``x.get('k')``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
            out.add(id(node.slice))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ('get', 'pop', 'setdefault')
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            out.add(id(node.args[0]))
    return out


def generic(name: str) -> bool:
    """A one-word name (``mode``, ``kp``): as a literal it is as often an XML tag, a field or
    a JSON key, so it counts only where it is used as a key (``p['mode']``)."""
    return name.isalpha()


def string_uses(names: set[str], root: Path = ROOT) -> dict[str, list[str]]:
    """``{relative path: ['line: name', ...]}`` of every literal naming a parameter."""
    hits: dict[str, list[str]] = {}
    for path in _sources(root):
        tree = ast.parse(path.read_text(), str(path))
        allowed, keys = _declarations(tree), _keys(tree)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and node.value in names
                and id(node) not in allowed
                and (not generic(node.value) or id(node) in keys)
            ):
                hits.setdefault(str(path.relative_to(root)), []).append(
                    f'{node.lineno}: {node.value}'
                )
    return hits


def test_every_parameter_name_is_written_once() -> None:
    hits = string_uses(declared_names())
    unexpected = [
        f'{path}:{h}'
        for path, hs in sorted(hits.items())
        for h in sorted(hs, key=lambda h: int(h.split(':')[0]))
        if h.split(': ')[1] not in ALLOWED.get(path, (frozenset(), ''))[0]
    ]
    assert not unexpected, (
        'parameter names as string literals outside their ParamSpec '
        'declaration (read them from the typed struct; a name as text: '
        'Struct.names()):\n' + '\n'.join(unexpected)
    )
    used = {(path, h.split(': ')[1]) for path, hs in hits.items() for h in hs}
    stale = sorted(
        (path, n) for path, (names, _) in ALLOWED.items() for n in names if (path, n) not in used
    )
    assert not stale, f'ALLOWED entries no longer needed: {stale}'


def _package(root: Path, source: str) -> None:
    """A package ``fjr_x`` under ``root`` with ``a.py`` = ``source``."""
    pkg = root / 'fjr_x'
    pkg.mkdir()
    (pkg / '__init__.py').write_text('')
    (pkg / 'a.py').write_text(source)


def test_the_check_finds_a_string_read(tmp_path: Path) -> None:
    _package(
        tmp_path,
        "S = [ParamSpec('a.b_s', 'double', 'x'),\n"
        "     ParamSpec('mode', 's', 'y')]\n"
        "v = p['a.b_s'] + q.get('mode')\n"
        "w = f'{x}' + 'mode'  # a one-word literal, not a key\n",
    )
    pkg = tmp_path / 'fjr_x'
    (pkg / 'a_gen.py').write_text("N = 'a.b_s'\n")
    assert string_uses({'a.b_s', 'mode'}, tmp_path) == {'fjr_x/a.py': ['3: a.b_s', '3: mode']}


#: Signature defaults that equal a declared default of the same (last) name but are not that
#: parameter, and why (the test fails when one is no longer found).
SAME_VALUE_NOT_THE_PARAMETER: dict[str, str] = {
    'fjr/api.py:simulate(seed=0)': 'the latency emulator seed, not sensor.seed',
    'fjr/api.py:sweep(seed=0)': "the sweep's sampling seed, not sensor.seed",
    'fjr_study/sweep.py:make_study(seed=0)': "the sweep's sampling seed, not sensor.seed",
    'fjr_study/tune.py:tune(seed=0)': "the optimiser's seed, not sensor.seed",
    'fjr_hardware/loader.py:load_hardware(robot_description=)': 'empty: none given',
    'fjr_plant/hardware.py:from_params(mode=lockstep)': 'the offline simulator steps by design',
    'fjr_ros/spin.py:realtime_priority(priority=0)': '0: RT_PRIORITY, not the parameter',
}


def declared_defaults() -> dict[str, set[str]]:
    """Last name component of each declared parameter -> the repr of its defaults."""
    out: dict[str, set[str]] = {}
    for ref in (*(t.specs for t in TARGETS), *EXTRA_SPECS):
        for s in _load(ref):
            if s.default is not None:
                out.setdefault(s.name.rsplit('.', 1)[-1], set()).add(repr(s.default))
    return out


def repeated_defaults(defaults: dict[str, set[str]], root: Path = ROOT) -> list[str]:
    """``path:function(arg=value)`` of every literal default equal to a declared default.

    A signature ``def f(controller='voltage')`` or a read ``x.get('mode', 'lockstep')`` that
    repeats what a ParamSpec declares: the two drift apart when the declaration changes.
    """
    found = []
    for path in _sources(root):
        rel = path.relative_to(root)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            pairs: list[tuple[str, ast.expr | None]] = []
            where = ''
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a, where = node.args, node.name
                pos = a.posonlyargs + a.args
                pairs = [(x.arg, d) for x, d in zip(pos[len(pos) - len(a.defaults) :], a.defaults)]
                pairs += [(x.arg, d) for x, d in zip(a.kwonlyargs, a.kw_defaults)]
            elif (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr in ('get', 'pop', 'setdefault')
                and len(node.args) == 2
                and isinstance(node.args[0], ast.Constant)
            ):
                where = node.func.attr
                pairs = [(str(node.args[0].value).rsplit('.', 1)[-1], node.args[1])]
            for name, d in pairs:
                if isinstance(d, ast.Constant) and repr(d.value) in defaults.get(name, ()):
                    found.append(f'{rel}:{where}({name}={d.value})')
    return found


def test_no_literal_default_repeats_a_declared_one() -> None:
    found = repeated_defaults(declared_defaults())
    unexpected = sorted(set(found) - set(SAME_VALUE_NOT_THE_PARAMETER))
    assert not unexpected, (
        'literal defaults equal to a ParamSpec default (take it from the typed struct, '
        'e.g. ControllerNodeParams.controller, or from the spec):\n' + '\n'.join(unexpected)
    )
    stale = sorted(set(SAME_VALUE_NOT_THE_PARAMETER) - set(found))
    assert not stale, f'SAME_VALUE_NOT_THE_PARAMETER entries no longer needed: {stale}'


def test_the_default_check_finds_a_signature_and_a_read(tmp_path: Path) -> None:
    _package(
        tmp_path,
        "def f(x, controller='voltage', *, mode='realtime'):\n"
        "    return info.get('mode', 'lockstep'), info.get('mode')\n",
    )
    defaults = {'controller': {"'voltage'"}, 'mode': {"'lockstep'"}}
    assert repeated_defaults(defaults, tmp_path) == [
        'fjr_x/a.py:f(controller=voltage)',
        'fjr_x/a.py:get(mode=lockstep)',
    ]
