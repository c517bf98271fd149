"""fjr_msgs_py."""
