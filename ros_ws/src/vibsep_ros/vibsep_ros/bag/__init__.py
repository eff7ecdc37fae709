"""rosbag2-compatible MCAP bags: writing, reading, repair, QoS records, the ``vibsep bag`` CLI.

Only :mod:`vibsep_ros.bag.qos` needs rclpy; the rest works in any Python with ``mcap``, so the
``vibsep bag`` tools run without a ROS installation. This file imports nothing on purpose.
"""
