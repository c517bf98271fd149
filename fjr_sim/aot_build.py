"""Build the ahead-of-time compiled lockstep loop (:mod:`fjr_sim.aot`) with ``numba.pycc``.

Kept apart from :mod:`fjr_sim.aot` (which :mod:`fjr_sim.fastsim` imports to load the
module) because building needs the loop's Python function from :mod:`fjr_sim.fastsim`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import sys
import tempfile

from fjr_sim.aot import PREFIX, ROOT, cache_dirs, key, module_file

#: The exported signature of the loop: the types Numba's JIT infers for the arguments
#: :func:`fjr_sim.fastsim.run_lockstep` passes (C-contiguous float64 / int64 arrays).
SIGNATURE = (
    'UniTuple(i8, 3)(f8[:, ::1], f8, f8[::1], f8[:, ::1], f8, i8, f8[::1], '
    'f8[:, ::1], f8[:, ::1], i8[::1], f8[:, ::1], f8[::1], b1, f8[::1], f8[::1], '
    'f8[:, ::1], f8[:, :, ::1], i8, i8)'
)


def build(root: Path = ROOT, directory: Path | None = None, force: bool = False) -> Path:
    """Compile the loop into its extension module (``numba.pycc``); the module's path.

    Parameters
    ----------
    root : Path
        The tree whose sources are compiled (this installation's; the key is of its sources).
    directory : Path, optional
        Where to write it; default the first writable of :func:`cache_dirs`.
    force : bool
        Build even when a module for the current key and Numba version is there.

    Other modules of the loop in that directory (stale keys) are deleted. The module is
    written under a temporary name and renamed, so a concurrent reader never sees half a file.
    A ``<module>.json`` beside it records the Numba, NumPy and Python versions it was built by.
    """
    import warnings

    import numba
    import numpy as np

    with warnings.catch_warnings():  # pycc is "pending deprecation" with no replacement yet
        warnings.simplefilter('ignore', numba.NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    from fjr_jit.jit import dispatcher
    from fjr_sim import fastsim

    name = PREFIX + key(root)
    target = directory if directory is not None else _writable(cache_dirs(root))
    path = module_file(name, target)
    meta = {
        'numba': numba.__version__,
        'numpy': np.__version__,
        'python': sys.version.split()[0],
        'key': name[len(PREFIX) :],
    }
    record = path.with_name(name + '.json')
    if (
        not force
        and path.is_file()
        and record.is_file()
        and json.loads(record.read_text()) == meta
    ):
        return path
    # The real dispatcher first: it puts the dispatchers of every kernel the loop calls into
    # fastsim's globals, where pycc's compilation of the function looks them up.
    func = dispatcher(fastsim.lockstep_loop_kernel).py_func
    with tempfile.TemporaryDirectory(prefix='fjr-aot-', dir=target) as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.export('lockstep_loop_kernel', SIGNATURE)(func)
        cc.compile()
        built = module_file(name, Path(tmp))
        for old in target.glob(PREFIX + '*'):
            if old.is_file():
                old.unlink()
        os.replace(built, path)
    record.write_text(json.dumps(meta))
    return path


def _writable(dirs: list[Path]) -> Path:
    for d in dirs:
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d, os.W_OK):
            return d
    raise OSError(f'no writable directory for the compiled loop among {dirs}')
