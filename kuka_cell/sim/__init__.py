"""The simulator layer: the cells (pure core, no rclpy: ``worlds.make_cell``, ``envs`` for Gymnasium) and
``sim_node``, which converts messages and calls the core."""
