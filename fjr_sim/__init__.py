"""fjr_sim: scenarios, the offline simulator and its compiled loop, metrics and claims."""

from fjr_jit.kernel_cache import purge_stale_kernels

purge_stale_kernels()
