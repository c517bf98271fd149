"""fjr_controller."""
