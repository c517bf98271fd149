"""fjr_study: studies of offline runs -- sweeps, tuning, readiness, their worker pool."""
