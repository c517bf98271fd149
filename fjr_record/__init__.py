"""Recording: the recorder node, what it keeps of a dirty topic, its health counters."""
