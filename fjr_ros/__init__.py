"""The rclpy helpers of fjr (floor 0.5: above fjr_msgs_py, below every node package).

QoS profiles and diagnostics (ros), declaring ParamSpecs (ros_params), spinning and
executors (spin), the node launcher (launch).
"""
