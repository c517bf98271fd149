"""Numba kernels compiled on first use: :mod:`fjr_jit.jit` (where the plant's use it too)."""

from fjr_jit.jit import dispatcher, lazy_njit, LazyKernel, resolve

__all__ = ['dispatcher', 'lazy_njit', 'LazyKernel', 'resolve']
