"""The ROS 2 nodes of this package: thin adapters between the graph and the rclpy-free core (controller, recorder)."""

__all__: list[str] = []  # a namespace: import from the modules
