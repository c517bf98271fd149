"""Numba tooling of fjr: lazily compiled kernels and the upkeep of their caches."""
