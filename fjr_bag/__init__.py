"""fjr_bag: the bag format (write, read, recover, repair, /tf); the recorder is fjr_record."""
