"""fjr_robot: the robot -- parameter declaration, typed parameters, URDF, kinematics, sensors."""

from fjr_jit.kernel_cache import purge_stale_kernels

purge_stale_kernels()
