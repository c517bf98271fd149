"""fjr_bringup."""
