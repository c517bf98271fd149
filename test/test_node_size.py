"""Every node file of the packages is a thin adapter: at most MAX_NODE_LINES lines.

Issue 22's "one loop": a node declares parameters, converts messages, calls a ROS-free core
and publishes; what is not adaptation lives in the cores (e.g. fjr_plant/run.py,
fjr_controller/stepping.py), where the unit tests reach it without ROS.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The most lines a node file (``fjr_*/**/*node*.py``) may have.
MAX_NODE_LINES = 250


def node_files(root: Path) -> list[Path]:
    """The node files of the ``fjr_*`` packages under ``root``."""
    return sorted(
        p
        for p in root.glob('fjr_*/**/*node*.py')
        if (root / p.relative_to(root).parts[0] / '__init__.py').exists()
    )


def too_long(root: Path, limit: int = MAX_NODE_LINES) -> dict[str, int]:
    """Node file (relative path) -> its line count, for those over ``limit``."""
    counts = {str(p.relative_to(root)): len(p.read_text().splitlines()) for p in node_files(root)}
    return {p: n for p, n in counts.items() if n > limit}


def test_every_node_file_is_at_most_250_lines():
    assert {'fjr_plant/node.py', 'fjr_controller/node.py'} <= {
        str(p.relative_to(ROOT)) for p in node_files(ROOT)
    }
    over = too_long(ROOT)
    assert not over, 'node files over %d lines (move what is not adaptation into a core): %s' % (
        MAX_NODE_LINES,
        ', '.join(f'{p} ({n})' for p, n in sorted(over.items())),
    )


def test_a_long_node_file_is_named(tmp_path):
    (tmp_path / 'fjr_x').mkdir()
    (tmp_path / 'fjr_x' / '__init__.py').write_text('')
    (tmp_path / 'fjr_x' / 'node.py').write_text('x = 1\n' * 251)
    (tmp_path / 'fjr_x' / 'small_node.py').write_text('x = 1\n' * 250)
    (tmp_path / 'fjr_x' / 'core.py').write_text('x = 1\n' * 999)
    assert too_long(tmp_path) == {'fjr_x/node.py': 251}
