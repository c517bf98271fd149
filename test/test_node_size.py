"""Every node file of the packages is a thin adapter: at most MAX_NODE_LINES lines.

Issue 22's "one loop": a node declares parameters, converts messages, calls a ROS-free core
and publishes; what is not adaptation lives in the cores (e.g. fjr_plant/run.py,
fjr_controller/stepping.py), where the unit tests reach it without ROS. A node file is a
``fjr_*/**/*node*.py`` file (not a node's parameter declarations, ``*_params.py``, or their
generated struct) or any module that defines a subclass of rclpy's ``Node``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The most lines a node file may have.
MAX_NODE_LINES = 250
#: Node files known to be over the budget, and why (a known debt: the test fails when
#: another file is over, and when an entry is within the budget again).
OVER_BUDGET: dict[str, str] = {}


def _defines_a_node(path: Path) -> bool:
    """Whether the module defines a class with a base named ``Node`` (rclpy's)."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ClassDef) and any(
            getattr(b, 'id', getattr(b, 'attr', None)) == 'Node' for b in node.bases
        ):
            return True
    return False


def _is_spec_data(path: Path) -> bool:
    """A node's parameter declarations or their generated struct (data, not an adapter)."""
    return path.stem.endswith(('_params', '_params_gen'))


def node_files(root: Path) -> list[Path]:
    """The node files of the ``fjr_*`` packages under ``root``."""
    return sorted(
        p
        for p in root.glob('fjr_*/**/*.py')
        if (root / p.relative_to(root).parts[0] / '__init__.py').exists()
        and (('node' in p.name and not _is_spec_data(p)) or _defines_a_node(p))
    )


def too_long(root: Path, limit: int = MAX_NODE_LINES) -> dict[str, int]:
    """Node file (relative path) -> its line count, for those over ``limit``."""
    counts = {str(p.relative_to(root)): len(p.read_text().splitlines()) for p in node_files(root)}
    return {p: n for p, n in counts.items() if n > limit}


def test_every_node_file_is_at_most_250_lines():
    assert {'fjr_plant/node.py', 'fjr_controller/node.py', 'fjr_record/recorder.py'} <= {
        str(p.relative_to(ROOT)) for p in node_files(ROOT)
    }
    over = too_long(ROOT)
    unexpected = {p: n for p, n in over.items() if p not in OVER_BUDGET}
    assert not unexpected, (
        'node files over %d lines (move what is not adaptation into a core): %s'
        % (MAX_NODE_LINES, ', '.join(f'{p} ({n})' for p, n in sorted(unexpected.items())))
    )
    stale = sorted(set(OVER_BUDGET) - set(over))
    assert not stale, f'OVER_BUDGET entries within the budget now: {stale}'


def test_a_long_node_file_is_named(tmp_path):
    (tmp_path / 'fjr_x').mkdir()
    (tmp_path / 'fjr_x' / '__init__.py').write_text('')
    (tmp_path / 'fjr_x' / 'node.py').write_text('x = 1\n' * 251)
    (tmp_path / 'fjr_x' / 'small_node.py').write_text('x = 1\n' * 250)
    (tmp_path / 'fjr_x' / 'core.py').write_text('x = 1\n' * 999)
    (tmp_path / 'fjr_x' / 'node_params.py').write_text('x = 1\n' * 999)  # declarations
    (tmp_path / 'fjr_x' / 'rec.py').write_text('class R(Node):\n    pass\n' + 'x = 1\n' * 249)
    assert too_long(tmp_path) == {'fjr_x/node.py': 251, 'fjr_x/rec.py': 251}
