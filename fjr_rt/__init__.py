"""Real-time set-up and tracing of a process (Linux scheduling, CPU affinity; ROS-free)."""
