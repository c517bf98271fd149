"""One exit-code table: :class:`~fjr_msgs_py.exit_codes.ExitCode`, its use sites and its docs."""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys

import pytest

from fjr_msgs_py.exit_codes import ExitCode, exit_code_table

ROOT = Path(__file__).resolve().parents[1]


def test_docs_exit_code_table_is_generated_from_the_enum():
    assert exit_code_table() in (ROOT / 'docs' / 'safety.md').read_text()


def test_every_code_has_its_own_value_and_docstring():
    assert len({int(c) for c in ExitCode}) == len(ExitCode)
    docs = [c.__doc__ for c in ExitCode]
    assert all(docs) and len(set(docs)) == len(docs) and ExitCode.__doc__ not in docs
    assert ExitCode.OK == 0 and all(0 < c < 256 for c in ExitCode if c is not ExitCode.OK)


def test_a_generated_table_row_per_code_with_pipes_escaped(monkeypatch):
    rows = exit_code_table().splitlines()[2:]
    assert [r.split(' | ')[0] for r in rows] == [f'| {int(c)}' for c in ExitCode]
    monkeypatch.setattr(ExitCode.OK, '__doc__', 'a | b')
    assert '| 0 | `OK` | a \\| b |' in exit_code_table()


def _exit_code_aliases(root: Path) -> list[str]:
    """``NAME = ExitCode.MEMBER`` at module level in the package code (an alias of a member)."""
    found = []
    for path in sorted(root.glob('fjr_*/**/*.py')):
        for node in ast.parse(path.read_text()).body:
            if (
                isinstance(node, ast.Assign)
                and isinstance(node.value, ast.Attribute)
                and isinstance(node.value.value, ast.Name)
                and node.value.value.id == 'ExitCode'
            ):
                found.append(f'{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}')
    return found


def test_no_module_aliases_an_exit_code(tmp_path):
    # each use site names the member itself (ExitCode.RECORD_FAILED), no EXIT_* alias
    assert _exit_code_aliases(ROOT) == []
    (tmp_path / 'fjr_x').mkdir()
    (tmp_path / 'fjr_x' / 'errors.py').write_text('EXIT_BAD = ExitCode.USAGE\n')
    assert _exit_code_aliases(tmp_path) == ['fjr_x/errors.py:1: EXIT_BAD = ExitCode.USAGE']


def test_the_compatibility_modules_are_gone():
    # the errors live in their packages (fjr_robot, fjr_sim, fjr_bag, fjr_msgs_py) only
    assert not (ROOT / 'fjr_plant' / 'errors.py').exists()
    assert not (ROOT / 'fjr_bringup' / 'errors.py').exists()


def test_a_startup_error_is_the_usage_code():
    pytest.importorskip('rclpy')
    from fjr_ros.ros_params import report_startup_error

    assert report_startup_error('x', ValueError('bad')) is ExitCode.USAGE == 2


def _literal_exit_codes(root: Path) -> list[str]:
    """``EXIT_* = <int>`` and ``sys.exit(<int>)`` / ``return <int>`` in a ``main`` of the code."""
    found = []
    for path in sorted(root.glob('fjr_*/**/*.py')):
        tree = ast.parse(path.read_text())
        where = path.relative_to(root)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Assign)
                and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, int)
                and any(isinstance(t, ast.Name) and t.id.startswith('EXIT_') for t in node.targets)
            ):
                found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
            if isinstance(node, ast.FunctionDef) and node.name.endswith('main'):
                for sub in ast.walk(node):
                    value = sub.value if isinstance(sub, ast.Return) else None
                    if (
                        isinstance(value, ast.Constant)
                        and isinstance(value.value, int)
                        and value.value != 0
                    ):
                        found.append(f'{where}:{sub.lineno}: {ast.unparse(sub)}')
            if (
                isinstance(node, ast.Call)
                and ast.unparse(node.func) in ('sys.exit', 'exit')
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and node.args[0].value not in (0, None)
            ):
                found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
    return found


def test_no_exit_code_is_written_outside_the_enum():
    assert _literal_exit_codes(ROOT) == []


def test_a_literal_exit_code_is_found(tmp_path):
    (tmp_path / 'fjr_x').mkdir()
    (tmp_path / 'fjr_x' / 'a.py').write_text(
        'import sys\nEXIT_BAD = 7\n\ndef main():\n    return 9\n\nsys.exit(8)\n'
    )
    assert [f.split(': ')[1] for f in _literal_exit_codes(tmp_path)] == [
        'EXIT_BAD = 7',
        'return 9',
        'sys.exit(8)',
    ]


def test_sys_exit_of_a_member_exits_with_its_value():
    proc = subprocess.run(
        [
            sys.executable,
            '-c',
            'import sys; from fjr_msgs_py.exit_codes '
            'import ExitCode; sys.exit(ExitCode.NOT_READY)',
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 5, proc.stderr
    assert f'{ExitCode.FOREIGN_PUBLISHER}' == '6'  # messages print the number
