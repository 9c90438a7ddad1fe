"""ROS 2 wrappers around the pure core. Everything here imports rclpy."""
