"""arm_bridge_node: the bridge's ROS side, over the core ``arm_bridge.bridge``."""
