"""The compiled lockstep loop ahead of time: a CPython extension module, loaded without Numba.

Numba's JIT costs every process that runs the loop the import of Numba (0.35-0.5 s) and the
loading of the cached machine code (≈ 1 s: hundreds of typing-registry refreshes), more than
a 20 s run itself. :func:`fjr_sim.aot_build.build` (``python -m fjr_bringup.warm`` runs
it, and ``make venv`` runs that) compiles the *same* Python function,
:func:`fjr_sim.fastsim.lockstep_loop_kernel` with every kernel it calls, with
``numba.pycc`` into an extension module; :func:`lockstep_loop` loads it with the import
machinery alone (NumPy, no Numba). There is no second definition of anything: the module is
machine code of the same source, and ``test/test_aot.py`` proves its arrays and bags
bit-identical to the JIT loop's and the step-by-step loop's.

Where and when: the module is named after :func:`key` — the SHA-256 of every kernel source
(:data:`fjr_jit.kernel_cache.KERNEL_SOURCES`), of this module and of the builder, the
interpreter and the NumPy version — and kept in the first writable of :func:`cache_dirs`
(this package's ``__pycache__/aot``, else ``$XDG_CACHE_HOME/fjr/aot``). After a kernel source
changed (a ``git pull`` into an editable install) no module has the new key: the loop then
runs on Numba's JIT (as before), and the process says so once on stderr. ``FJR_AOT=0``
selects the JIT silently.
"""

from __future__ import annotations

import hashlib
from importlib.machinery import EXTENSION_SUFFIXES, ExtensionFileLoader
import importlib.util
import os
from pathlib import Path
import platform
import sys
from typing import Any, Callable, TextIO

from fjr_jit.kernel_cache import kernel_digest

#: Extension modules are named PREFIX + key.
PREFIX = 'fjr_lockstep_'
#: ``FJR_AOT=0`` in the environment: run the JIT loop even when the module is there.
ENV = 'FJR_AOT'

ROOT = Path(__file__).resolve().parents[1]
_PACKAGE = Path(__file__).resolve().parent.name  # this module's and the builder's package
_state: dict[str, Any] = {'checked': False, 'loop': None}


def key(root: Path = ROOT) -> str:
    """The key of the loop's module for the sources under ``root`` (16 hex digits).

    SHA-256 of the kernel sources (:func:`fjr_jit.kernel_cache.kernel_digest`), of this
    module's and :mod:`fjr_sim.aot_build`'s sources (the signature), the interpreter's
    cache tag, the machine and NumPy's version (the extension is built against NumPy's C API).
    """
    import numpy as np

    h = hashlib.sha256()
    here = root / _PACKAGE
    for part in (
        kernel_digest(root).encode(),
        (here / 'aot.py').read_bytes(),
        (here / 'aot_build.py').read_bytes(),
        sys.implementation.cache_tag.encode(),
        platform.machine().encode(),
        np.__version__.encode(),
    ):
        h.update(part + b'\0')
    return h.hexdigest()[:16]


def cache_dirs(root: Path = ROOT) -> list[Path]:
    """Where the module is looked for, in order (the build writes into the first writable)."""
    user = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'fjr' / 'aot'
    return [root / _PACKAGE / '__pycache__' / 'aot', user]


def module_file(name: str, directory: Path) -> Path:
    """The extension module ``name``'s file in ``directory``."""
    return directory / (name + EXTENSION_SUFFIXES[0])


def find(root: Path = ROOT) -> Path | None:
    """The module file for the current sources, or None."""
    name = PREFIX + key(root)
    for d in cache_dirs(root):
        path = module_file(name, d)
        if path.is_file():
            return path
    return None


def _load(path: Path) -> Callable[..., tuple[int, int, int]]:
    name = path.name.split('.')[0]
    loader = ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:  # pragma: no cover - a file location always gives a spec
        raise ImportError(f'no module spec for {path}')
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    loop: Callable[..., tuple[int, int, int]] = module.lockstep_loop_kernel
    return loop


def lockstep_loop(
    stream: TextIO | None = None, root: Path = ROOT
) -> Callable[..., tuple[int, int, int]] | None:
    """The ahead-of-time compiled loop for the current sources, or None (use the JIT).

    Checked once per process; when the module is missing, stale (built from other sources)
    or fails to load, one line on ``stream`` (default: ``sys.stderr`` at the call) says so and
    that the JIT runs instead.
    """
    if _state['checked']:
        loop: Callable[..., tuple[int, int, int]] | None = _state['loop']
        return loop
    _state['checked'] = True
    if os.environ.get(ENV, '1') == '0':
        return None
    path = find(root)
    reason = ''
    if path is not None:
        try:
            _state['loop'] = _load(path)
        except (ImportError, OSError, AttributeError) as exc:
            reason = f'failed to load ({exc})'
    elif any(any(d.glob(PREFIX + '*')) for d in cache_dirs(root) if d.is_dir()):
        reason = 'stale (built from other kernel sources)'
    else:
        reason = 'not built'
    if reason:
        stream = sys.stderr if stream is None else stream
        stream.write(
            f'fjr: the ahead-of-time compiled simulation loop is {reason}; running '
            "on Numba's JIT (`python -m fjr_bringup.warm` builds it)\n"
        )
        stream.flush()
    return _state['loop']
