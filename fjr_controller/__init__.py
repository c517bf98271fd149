"""fjr_controller."""

from fjr_jit.kernel_cache import purge_stale_kernels

purge_stale_kernels()
