"""``python -m fjr_ros.launch MODULE [ARGS ...]``: a node module's ``main()``, then exit.

What ``fjr run`` starts each of its processes with: ``MODULE`` (e.g. ``fjr_plant.node``)
runs as ``python -m MODULE ARGS`` would run it -- its ``main()`` with ``sys.argv`` set to
``[MODULE, *ARGS]`` -- and the process then ends with ``main()``'s exit code through
:func:`fjr_ros.spin.exit_process`, without the interpreter's teardown (about 0.3 s of
CPU per process at the end of every run; the node has closed what it owns by then).
"""

from __future__ import annotations

import importlib
import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``MODULE``'s ``main()`` with ``ARGS`` (module docstring); returns its exit code."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ('-h', '--help'):
        print(__doc__.strip())
        return 0 if argv else 2
    module = importlib.import_module(argv[0])
    sys.argv = [argv[0], *argv[1:]]
    return int(module.main() or 0)


if __name__ == '__main__':
    from fjr_ros.spin import exit_process

    exit_process(main())
