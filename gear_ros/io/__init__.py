# noqa: A005 (gear_ros.io: always imported by its full name, never as plain io)
"""Recording I/O without rclpy: ros2-profile MCAP files and Rerun recordings."""
