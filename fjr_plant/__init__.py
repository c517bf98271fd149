"""fjr_plant."""
