"""``kuka-cell node list``: every node of the graph by its full name (``ros2 node list`` on rclpy)."""
from __future__ import annotations

import argparse
import sys

import rclpy

from cell_apps.topic import DISCOVERY_S, Graph
from cell_base.ros.node import ros_init, split_ros_args


def main(args=None, prog="kuka-cell node") -> int:
    own, ros = split_ros_args(sys.argv[1:] if args is None else list(args))
    p = argparse.ArgumentParser(prog=prog, description="the nodes of the graph (ros2 node list)")
    p.add_argument("verb", choices=("list",))
    p.add_argument("--spin-time", type=float, default=DISCOVERY_S, help="seconds to discover the graph first")
    o = p.parse_args(own)
    ros_init(args=[prog] + ros)
    g = Graph("kuka_cell_node_list")
    try:
        g.spin(o.spin_time)
        g.await_node_names(g.topics())
        for name, ns in sorted(g.node.get_node_names_and_namespaces(), key=lambda x: (x[1], x[0])):
            full = f"{ns.rstrip('/')}/{name}"
            if full != g.node.get_fully_qualified_name():
                print(full)
        return 0
    finally:
        g.close()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
