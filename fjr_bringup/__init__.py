"""fjr_bringup."""

from fjr_msgs_py.kernel_cache import purge_stale_kernels

purge_stale_kernels()
