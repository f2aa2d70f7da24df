"""ROS 2 nodes: thin rclpy adapters over gear_ros.loop and gear_ros.core (one module each)."""
