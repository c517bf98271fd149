"""fjr_robot: the robot -- parameters, URDF, kinematics, rigid-body dynamics, sensors."""
