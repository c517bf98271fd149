"""Numba kernels compiled on first use: :mod:`fjr_msgs_py.jit` (where the plant's use it too)."""

from fjr_msgs_py.jit import dispatcher, lazy_njit, LazyKernel, resolve

__all__ = ['dispatcher', 'lazy_njit', 'LazyKernel', 'resolve']
