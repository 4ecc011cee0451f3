"""The agent layer: policies on features or latents (stable-baselines3), training in-process and through the
ROS graph, the evaluation's episodes, the agent core (no rclpy) and ``rl_agent.ros.agent_node``."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
