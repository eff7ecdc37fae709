"""Windows of stamped samples to operating figures and diagnoses (no rclpy: the offline tools use it)."""
