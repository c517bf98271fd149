"""The chattering index's two constants (SPEC §5), defined once; ROS-free.

The offline metrics (:mod:`fjr_sim.metrics`), the controller manager's loop statistics
(:mod:`fjr_manager.stats`) and the default of its ``thresholds.chatter_jump_v`` parameter
all count chatter with these.
"""

#: Voltage jump [V] between consecutive steps counted by the chattering index.
CHATTER_JUMP_V = 2.0
#: Start of the chattering window [s]: the start-up transient is not chatter.
CHATTER_FROM_S = 1.0
