"""The per-step messages of sim_node: cell_base.cdr (bytes from numpy) vs message objects + rclpy's serializer.

For states of a Pick/sens cell (4-block tower) and a Pick/all row of 9 (19 blocks), times
building and serializing cell_state, features and joint_states both ways, in one run
(alternating, medians of --rounds), and prints microseconds per step and the ratio.

    .venv/bin/python bench/cdr_speed.py [--rounds 5] [--n 2000]
"""
from __future__ import annotations

import argparse
import statistics
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--n", type=int, default=2000, help="messages per timing")
    opts = parser.parse_args()
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message

    from cell_base import cdr, convert
    from kuka_sim.ros.sim_node import SimNode
    rclpy.init()
    for label, params in (("pick/sens, 4-block tower", {"tower_height": 4}),
                          ("pick/all, row of 9 (19 blocks)", {"layout": "row", "tower_height": 9,
                                                              "observation_space": "all"})):
        node = SimNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()] +
                       [Parameter("seed", value=1)])
        node.apply([0.02, 0.0, -0.02, 0.0])

        def ours(node=node):
            stamp = node.stamp()
            sec, nsec = stamp.sec, stamp.nanosec
            node.cell.touch()  # measure the state anew, as every step does
            cdr.cell_state(sec, nsec, node.state_values())
            space, data = node.feature_values()
            cdr.features(sec, nsec, "world", node.cell.step_index, node.episode_id, space, data)
            names, pos, vel = node.cell.joint_state()
            cdr.joint_state(sec, nsec, "", names, pos, vel)

        def rclpy_way(node=node):
            stamp = node.stamp()
            node.cell.touch()
            serialize_message(node.cell_state())
            serialize_message(node.features_msg())
            names, pos, vel = node.cell.joint_state()
            serialize_message(convert.joint_state_msg(names, pos, vel, stamp))

        times = {"cdr": [], "rclpy": []}
        for _ in range(opts.rounds):
            for name, fn in (("cdr", ours), ("rclpy", rclpy_way)):
                t0 = time.perf_counter()
                for _ in range(opts.n):
                    fn()
                times[name].append((time.perf_counter() - t0) / opts.n * 1e6)
        a, b = statistics.median(times["cdr"]), statistics.median(times["rclpy"])
        print(f"{label}: cell_base.cdr {a:.1f} us/step, message objects + rclpy serialize {b:.1f} us/step "
              f"(both include measuring the state): rclpy / cdr = {b / a:.2f}")
        node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
