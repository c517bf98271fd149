"""fjr_sim: scenarios, the offline simulator and its compiled loop, metrics and claims."""
