"""ROS 2 nodes of the vibsep live twin: thin message conversion over vibsep_core."""
