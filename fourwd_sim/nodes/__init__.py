"""rclpy nodes: thin shells that convert messages and keep time; the core does the physics."""
