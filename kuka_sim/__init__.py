"""The simulator layer: the cells (pure core, no rclpy: ``worlds.make_cell``, ``envs`` for Gymnasium) and
``kuka_sim.ros.sim_node``, which converts messages and calls the core."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
