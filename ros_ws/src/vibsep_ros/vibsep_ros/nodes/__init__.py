"""The twin's ROS 2 nodes, one module each (the node class and its ``main``)."""
