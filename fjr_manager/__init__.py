"""The controller manager: the control loop, its statistics, and the node that owns it."""
