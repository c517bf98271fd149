"""fjr_controller: the control laws, baselines, trajectories and their nodes."""
