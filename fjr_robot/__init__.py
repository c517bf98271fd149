"""fjr_robot: the robot -- parameter declaration, typed parameters, URDF, kinematics, sensors."""

from fjr_msgs_py.kernel_cache import purge_stale_kernels

purge_stale_kernels()
