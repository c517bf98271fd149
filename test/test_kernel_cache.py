"""The numba kernel cache follows the sources of every kernel module (fjr_jit/kernel_cache)."""

from __future__ import annotations

from pathlib import Path

from fjr_jit.kernel_cache import KERNEL_SOURCES, purge_stale_kernels


def _tree(root: Path) -> list[Path]:
    cached = []
    for rel in KERNEL_SOURCES:
        src = root / rel
        src.parent.mkdir(parents=True, exist_ok=True)
        src.write_text(f'# {rel}\n')
        pyc = src.parent / '__pycache__'
        pyc.mkdir(exist_ok=True)
        for suffix in ('kernel-12.py312.nbi', 'kernel-12.py312.1.nbc'):
            cached.append(pyc / f'{src.stem}.{suffix}')
            cached[-1].write_bytes(b'x')
    (root / 'fjr_plant' / '__pycache__' / 'other.kernel-1.py312.nbi').write_bytes(b'y')
    return cached


def test_a_changed_kernel_source_purges_every_kernel_cache(tmp_path):
    cached = _tree(tmp_path)
    assert purge_stale_kernels(tmp_path)  # no record yet: purged, hash recorded
    assert not any(f.exists() for f in cached)
    assert (tmp_path / 'fjr_plant' / '__pycache__' / 'other.kernel-1.py312.nbi').exists()
    for f in cached:
        f.write_bytes(b'x')
    assert not purge_stale_kernels(tmp_path)  # sources unchanged: caches kept
    assert all(f.exists() for f in cached)
    # one callee changes: the callers' caches (inlined copies) go too
    (tmp_path / 'fjr_robot' / 'dynamics.py').write_text('# changed\n')
    assert purge_stale_kernels(tmp_path)
    assert not any(f.exists() for f in cached)
