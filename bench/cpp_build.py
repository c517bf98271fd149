"""Build (once, cached) the C++ pinocchio ABA timer ``bench/cpp/pin_aba_bench.cpp``.

Needs g++ and the headers that the ``pin`` and ``cmeel-eigen`` wheels install under
``site-packages/cmeel.prefix`` (bench/requirements.txt). Compiling takes 1-2 minutes (Boost and
pinocchio templates); the binary is cached in ``bench/_build/`` keyed by a hash of the source
and flags. ``python -m bench.cpp_build`` builds it ahead of a ``--quick`` run.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig
import time

HERE = Path(__file__).resolve().parent
SRC = HERE / 'cpp' / 'pin_aba_bench.cpp'
BUILD = HERE / '_build'
# Pinocchio's exported CMake compile definitions (lib/cmake/pinocchio/*.cmake).
DEFINES = [
    '-DBOOST_MPL_LIMIT_LIST_SIZE=30',
    '-DBOOST_MPL_LIMIT_VECTOR_SIZE=30',
    '-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS',
    '-DBOOST_FUSION_INVOKE_MAX_ARITY=12',
]
FLAGS = ['-O3', '-DNDEBUG', '-std=c++17', '-march=native']


def cmeel_prefix() -> Path:
    """``site-packages/cmeel.prefix`` of this interpreter."""
    return Path(sysconfig.get_paths()['purelib']) / 'cmeel.prefix'


def binary_path() -> Path:
    """Where the binary of the current source and flags lives."""
    h = hashlib.sha256(SRC.read_bytes() + json.dumps(FLAGS + DEFINES).encode()).hexdigest()[:12]
    return BUILD / f'pin_aba_bench-{h}'


def build(allow_compile: bool = True) -> tuple[Path | None, str]:
    """Path of the built binary (compiling if needed and allowed) and a status note."""
    out = binary_path()
    if out.exists():
        return out, 'cached'
    if not allow_compile:
        return None, 'not built (run `python -m bench.cpp_build` once; takes 1-2 min)'
    gxx = shutil.which('g++')
    prefix = cmeel_prefix()
    if gxx is None:
        return None, 'g++ not found'
    if (
        not (prefix / 'include' / 'pinocchio').is_dir()
        or not (prefix / 'include' / 'eigen3' / 'Eigen').is_dir()
    ):
        return (
            None,
            f'pinocchio/Eigen headers not found under {prefix} (pip install -r '
            'bench/requirements.txt)',
        )
    BUILD.mkdir(exist_ok=True)
    cmd = [
        gxx,
        *FLAGS,
        *DEFINES,
        f'-I{prefix / "include"}',
        f'-I{prefix / "include" / "eigen3"}',
        str(SRC),
        '-o',
        str(out) + '.tmp',
        f'-L{prefix / "lib"}',
        f'-Wl,-rpath,{prefix / "lib"}',
        '-lpinocchio_default',
    ]
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        return None, 'compile failed: ' + res.stderr[-2000:]
    Path(str(out) + '.tmp').rename(out)
    return out, f'compiled in {time.monotonic() - t0:.0f} s'


if __name__ == '__main__':
    path, note = build()
    print(path, note)
    sys.exit(0 if path else 1)
