"""fjr_bag: recording (the recorder node) and the bag format (write, read, recover, /tf)."""
