"""Numba kernels compiled on first use: :func:`lazy_njit` defers importing Numba.

Importing the laws (``fjr_controller.law``, ``fjr_controller.baselines``) and the plant
(``fjr_robot.dynamics``, ``model``, ``sensor``, ``core``) then costs no Numba import
(0.35-0.5 s): a scenario can be loaded, a report made, ``--help`` printed or the lockstep loop
run from its ahead-of-time compiled module (:mod:`fjr_sim.aot`) without it.
The first call of a kernel, or :func:`dispatcher`, makes the real ``numba.njit`` dispatcher
(same options, same on-disk cache, purged first if a kernel source changed:
:func:`fjr_jit.kernel_cache.purge_stale_kernels`, so importing a package deletes nothing)
and puts it in place of the lazy kernel in the defining module, as do the kernels it calls,
so compiled callers see real dispatchers.
"""

from __future__ import annotations

import sys
from typing import Any, Callable


class LazyKernel:
    """A function to be ``numba.njit``-ed with ``options`` on first use."""

    def __init__(self, func: Callable[..., Any], options: dict[str, Any]) -> None:
        self.func = func
        self.options = options
        self.__doc__ = func.__doc__
        self.__name__ = func.__name__
        self.__wrapped__ = func
        self._dispatcher: Any = None

    def dispatcher(self) -> Any:
        """The ``numba.njit`` dispatcher (made once; the kernels it calls made first)."""
        if self._dispatcher is None:
            from numba import njit

            from fjr_jit.kernel_cache import purge_stale_kernels

            purge_stale_kernels()  # once per process, before any kernel's cache is read
            names = self.func.__globals__
            for name in self.func.__code__.co_names:  # callees, before the caller compiles
                callee = names.get(name)
                if isinstance(callee, LazyKernel):
                    names[name] = callee.dispatcher()
            self._dispatcher = njit(**self.options)(self.func)
            module = sys.modules.get(self.func.__module__)
            if module is not None and getattr(module, self.__name__, None) is self:
                setattr(module, self.__name__, self._dispatcher)
        return self._dispatcher

    def __call__(self, *args: Any) -> Any:
        """Call the compiled kernel (compiled, or loaded from the cache, on the first call)."""
        return self.dispatcher()(*args)


def lazy_njit(**options: Any) -> Callable[[Callable[..., Any]], LazyKernel]:
    """``numba.njit(**options)``, compiled and even imported only on first use."""

    def wrap(func: Callable[..., Any]) -> LazyKernel:
        return LazyKernel(func, options)

    return wrap


def dispatcher(kernel: Any) -> Any:
    """The real dispatcher of a kernel (a :class:`LazyKernel` or one already)."""
    return kernel.dispatcher() if isinstance(kernel, LazyKernel) else kernel


def resolve(namespace: dict[str, Any]) -> None:
    """Replace every :class:`LazyKernel` in ``namespace`` (a module's globals) by its dispatcher.

    A module whose own ``numba.njit`` kernels call lazy kernels it imported calls this at
    import, so Numba finds dispatchers when it compiles them.
    """
    for name, value in list(namespace.items()):
        if isinstance(value, LazyKernel):
            namespace[name] = value.dispatcher()
