"""The base layer's ROS side: the interface contract (topic names, types, QoS), how a node is declared, parsed and
run, and the nodes' spin loop. The only part of ``cell_base`` that imports rclpy."""
