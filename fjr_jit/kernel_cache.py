"""Numba's on-disk kernel cache, kept consistent with the sources of every fjr kernel.

Numba keys a cached kernel on its own source file only. A kernel that calls kernels of other
files (the plant's RK4 period calls the Newton–Euler kernels of ``dynamics.py``; the compiled
lockstep loop calls the law, sensor and plant kernels) keeps running its old machine code
after one of those files changed, silently, e.g. after a ``git pull`` into an editable
install. :func:`purge_stale_kernels` prevents that: it hashes the sources of every module
that defines kernels and, when the hash differs from the one recorded with the cache, deletes
the cached kernels of those modules (they are compiled again on first use). The first kernel
a process makes (:meth:`fjr_jit.jit.LazyKernel.dispatcher`) calls it, before any cache is
read; importing a package has no such side effect.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
from pathlib import Path

#: Every module of the tree that defines Numba kernels (paths from the tree's root).
KERNEL_SOURCES: tuple[str, ...] = (
    'fjr_robot/dynamics.py',
    'fjr_plant/model.py',
    'fjr_robot/sensor.py',
    'fjr_plant/core.py',
    'fjr_plant/read_kernel.py',
    'fjr_controller/law.py',
    'fjr_controller/baselines.py',
    'fjr_sim/fastsim.py',
)

_ROOT = Path(__file__).resolve().parents[1]
_STAMP = 'fjr-kernels.sha256'
_checked = False


def kernel_digest(root: Path = _ROOT) -> str:
    """SHA-256 (hex) of the sources of :data:`KERNEL_SOURCES` under ``root``."""
    h = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        path = root / rel
        if path.is_file():
            h.update(rel.encode() + b'\0' + path.read_bytes() + b'\0')
    return h.hexdigest()


def purge_stale_kernels(root: Path = _ROOT) -> bool:
    """Delete the cached kernels of :data:`KERNEL_SOURCES` if any of those sources changed.

    Parameters
    ----------
    root : Path
        The tree holding the packages (default: this installation's).

    Returns
    -------
    bool
        True if caches were deleted (or there was no record yet).

    Runs once per process; concurrent processes serialise on a lock file, so the first one
    purges and records the new hash and the others find it recorded. A tree that cannot be
    written (a system install) is left alone: its sources do not change under it.
    """
    global _checked
    if _checked and root == _ROOT:
        return False
    _checked = root == _ROOT
    cache = root / 'fjr_jit' / '__pycache__'
    digest = kernel_digest(root)
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / (_STAMP + '.lock'), 'a') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            stamp = cache / _STAMP
            if stamp.is_file() and stamp.read_text() == digest:
                return False
            for rel in KERNEL_SOURCES:
                src = root / rel
                for f in (src.parent / '__pycache__').glob(f'{src.stem}.*.nb[ic]'):
                    f.unlink(missing_ok=True)
            tmp = stamp.with_suffix('.tmp')
            tmp.write_text(digest)
            os.replace(tmp, stamp)
            return True
    except OSError:
        return False
