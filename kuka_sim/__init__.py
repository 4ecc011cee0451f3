"""The simulator layer: the cells (pure core, no rclpy: ``worlds.make_cell``, ``envs`` for Gymnasium) and
``kuka_sim.ros.sim_node``, which converts messages and calls the core."""
