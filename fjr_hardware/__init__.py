"""Hardware interfaces: the robot behind the controller manager (:mod:`.interface`)."""
