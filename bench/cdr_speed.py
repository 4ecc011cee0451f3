"""The per-step messages of sim_node: cell_base.cdr (bytes from numpy) vs message objects + rclpy's serializer, and
vs rosbags' dataclasses + its CDR serializer (``Typestore.serialize_cdr``, the bag tools' library).

For states of a Pick/sens cell (4-block tower) and a Pick/all row of 9 (19 blocks), times
building and serializing cell_state, features and joint_states all three ways, in one run
(alternating, medians of --rounds), and prints microseconds per step and the ratios. The three give the same
bytes (checked before timing).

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

        rosbags_way = rosbags_serializer(node)
        check_same_bytes(node, rosbags_way)
        times = {"cdr": [], "rclpy": [], "rosbags": []}
        for r in range(opts.rounds):
            ways = [("cdr", ours), ("rclpy", rclpy_way), ("rosbags", lambda f=rosbags_way: f()[0])]
            for name, fn in (ways if r % 2 == 0 else ways[::-1]):
                t0 = time.perf_counter()
                for _ in range(opts.n):
                    fn()
                times[name].append((time.perf_counter() - t0) / opts.n * 1e6)
        a, b, c = (statistics.median(times[k]) for k in ("cdr", "rclpy", "rosbags"))
        print(f"{label}: cell_base.cdr {a:.1f} us/step, message objects + rclpy serialize {b:.1f} us/step, rosbags "
              f"{c:.1f} us/step (all include measuring the state): rclpy / cdr = {b / a:.2f}, rosbags / cdr = "
              f"{c / a:.2f}")
        node.destroy_node()
    rclpy.shutdown()
    return 0


def rosbags_serializer(node):
    """One step's three messages as rosbags dataclasses, serialized by rosbags (``Typestore.serialize_cdr``)."""
    import numpy as np

    from cell_apps.bag.common import typestore
    store = typestore()
    T = store.types
    Header, Time, Pose = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Pose"]
    Point, Quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    CellState, Features, JointState = (T["kuka_cell_msgs/msg/CellState"], T["kuka_cell_msgs/msg/Features"],
                                       T["sensor_msgs/msg/JointState"])

    def pose(p):
        return Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quat(x=p[3], y=p[4], z=p[5], w=p[6]))

    def step():
        stamp = node.stamp()
        node.cell.touch()
        v = node.state_values()
        head = Header(stamp=Time(sec=stamp.sec, nanosec=stamp.nanosec), frame_id=v.frame_id)
        state = CellState(
            header=head, step=v.step, episode_id=v.episode_id, seed=v.seed, world=v.world, task=v.task, layout=v.layout,
            tower_height=v.tower_height, gripper_pose=pose(v.gripper_pose), gripper_yaw=v.gripper_yaw,
            goal=Point(x=v.goal[0], y=v.goal[1], z=v.goal[2]), block_poses=[pose(p) for p in v.block_poses],
            goal_block=v.goal_block, grasped=v.grasped, joint_positions=np.asarray(v.joint_positions, np.float64),
            status=v.status, status_reason=v.status_reason, reward=v.reward, block_displacement=v.block_displacement,
            rejected_commands=v.rejected_commands)
        space, data = node.feature_values()
        feats = Features(header=head, step=node.cell.step_index, episode_id=node.episode_id, space=space,
                         data=np.asarray(data, np.float32))
        names, pos, vel = node.cell.joint_state()
        joints = JointState(header=Header(stamp=head.stamp, frame_id=""), name=list(names),
                            position=np.asarray(pos, np.float64), velocity=np.asarray(vel, np.float64),
                            effort=np.zeros(0, np.float64))
        return [store.serialize_cdr(state, "kuka_cell_msgs/msg/CellState"),
                store.serialize_cdr(feats, "kuka_cell_msgs/msg/Features"),
                store.serialize_cdr(joints, "sensor_msgs/msg/JointState")]

    return lambda: (step(), None)


def check_same_bytes(node, rosbags_way) -> None:
    """cell_base.cdr and rosbags give this step the same bytes, and rclpy reads them as the message objects the
    rclpy way serializes (its own bytes may differ in alignment padding only), else the timing compares different
    work."""
    from rclpy.serialization import deserialize_message

    from cell_base import cdr, convert
    stamp = node.stamp()
    sec, nsec = stamp.sec, stamp.nanosec
    space, data = node.feature_values()
    names, pos, vel = node.cell.joint_state()
    ours = [bytes(cdr.cell_state(sec, nsec, node.state_values())),
            bytes(cdr.features(sec, nsec, "world", node.cell.step_index, node.episode_id, space, data)),
            bytes(cdr.joint_state(sec, nsec, "", names, pos, vel))]
    objects = [node.cell_state(), node.features_msg(), convert.joint_state_msg(names, pos, vel, stamp)]
    bags = [bytes(b) for b in rosbags_way()[0]]
    for name, a, msg, c in zip(("cell_state", "features", "joint_states"), ours, objects, bags):
        if a != c or deserialize_message(a, type(msg)) != msg:
            raise SystemExit(f"{name}: the serializers disagree (cdr == rosbags: {a == c})")


if __name__ == "__main__":
    raise SystemExit(main())
