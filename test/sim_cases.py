"""Constants shared by the offline simulator's tests (test_simulate, test_cli, test_claims)."""

#: The joints of Sim 1 (config/robot.yaml).
JOINTS = ['joint1', 'joint2', 'joint3']
