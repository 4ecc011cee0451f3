"""The agent layer: policies on features or latents (stable-baselines3), training in-process and through the
ROS graph, evaluation and the thesis tables, the agent core (no rclpy) and agent_node."""
