"""sim_node: the simulator's ROS side. It converts messages and calls the cells of ``kuka_sim`` (no rclpy there)."""
