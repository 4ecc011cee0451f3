"""sim_node as a real arm's stand-in: it takes the standard commands (TwistStamped, JointTrajectory) and, in the
real-cell profile, keeps its ground truth under evaluation/ (in-process executor, real Fast DDS)."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from helpers import reset, spin_until, start
from kuka_cell_msgs.msg import CellState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cell_base.ros import contract
from kuka_sim.arm_limits import GRIPPER_RANGE
from kuka_sim.kinematics import COMMANDED_JOINTS, ArmModel
from kuka_sim.worlds import make_cell

KUKA_CELL = Path(sys.executable).parent / "kuka-cell"
SHIFT = [0.03, -0.02, -0.04, 0.1]
RATE = 10.0


def _twist(v, frame="world"):
    msg = TwistStamped()
    msg.header.frame_id = frame
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) * RATE for x in v[:3])
    msg.twist.angular.z = float(v[3]) * RATE
    return msg


def _trajectory(names, positions, frame=""):
    msg = JointTrajectory(joint_names=list(names))
    msg.header.frame_id = frame
    msg.points = [JointTrajectoryPoint(positions=[float(p) for p in positions])] if positions is not None else []
    return msg


@pytest.fixture
def stand_in(ros):
    sim, rec = start(ros, task="reach", layout="free", rate_hz=RATE)
    twist = rec.node.create_publisher(TwistStamped, contract.TWIST_COMMAND, contract.RELIABLE)
    traj = rec.node.create_publisher(JointTrajectory, contract.JOINT_TRAJECTORY, contract.RELIABLE)
    assert spin_until(ros[1], lambda: twist.get_subscription_count() > 0 and traj.get_subscription_count() > 0)
    assert reset(ros, rec, use_seed=True, seed=6).success
    return sim, rec, twist, traj


def _next_step(ros, rec, k):
    assert spin_until(ros[1], lambda: any(s.step == k for s in rec.got[contract.CELL_STATE]), 10.0), f"no step {k}"


def test_a_twist_and_a_joint_trajectory_each_move_the_arm_as_the_gripper_shift_would(ros, stand_in):
    sim, rec, twist, traj = stand_in
    model = ArmModel(sim.config.grasp_point)
    try:
        _next_step(ros, rec, 1)
        twist.publish(_twist(SHIFT))
        _next_step(ros, rec, 2)
        names, pos, _ = sim.cell.joint_state()
        model.set_joints(names, pos)
        yaw = model.joints()[7] - SHIFT[3]
        traj.publish(_trajectory(COMMANDED_JOINTS, [*model.ik(model.grasp() + SHIFT[:3], yaw), yaw]))
        _next_step(ros, rec, 3)
        with make_cell(sim.config) as cell:
            cell.reset(seed=6)
            cell.step(SHIFT)
            cell.step(SHIFT)
            np.testing.assert_allclose(sim.cell.grasp_point(), cell.grasp_point(), atol=1e-6)
        assert sim.rejected == 0
    finally:
        model.close()


def test_bad_standard_commands_are_rejected_counted_and_move_nothing(ros, stand_in):
    sim, rec, twist, traj = stand_in
    _next_step(ros, rec, 1)
    grip = sim.cell.grasp_point().copy()
    bad_twist = _twist(SHIFT)
    bad_twist.twist.angular.x = 0.3
    for msg in (_twist([math.nan, 0, 0, 0]), _twist(SHIFT, frame="camera_xz_optical"), bad_twist):
        twist.publish(msg)
    for msg in (_trajectory(["J0"], [math.inf]), _trajectory(["J1"], [3.0]), _trajectory(["J0", "J7"], [0, 0]),
                _trajectory(["J0"], None)):
        traj.publish(msg)
    assert spin_until(ros[1], lambda: sim.rejected == 7, 10.0), (sim.rejected, sim.last_rejection)
    assert sim.cell.step_index == 1 and np.array_equal(sim.cell.grasp_point(), grip)


def test_the_real_cell_profile_keeps_the_ground_truth_under_evaluation_only(ros):
    sim, rec = start(ros, profile="real")
    _, executor = ros
    truth = set(contract.EVALUATION_TOPICS)
    ns = sim.get_namespace().rstrip("/")

    def offered(topic):
        return sim.get_publishers_info_by_topic(f"{ns}/{topic}")

    assert spin_until(executor, lambda: all(offered(t) for t in truth))
    assert not any(offered(t) for t in contract.GROUND_TRUTH)
    assert all(offered(t) for t in (contract.JOINT_STATES, contract.CLOCK, contract.camera_topic("camera_xz")))
    got = []
    rec.node.create_subscription(CellState, contract.evaluation_topic(contract.CELL_STATE), got.append,
                                 contract.LATCHED_QUEUE)
    assert spin_until(executor, lambda: bool(got)) and got[-1].step == 1
    assert "evaluation/cell_state" in sim.ready_line() and "real profile" in sim.ready_line()


def _bounded(names, positions) -> float:
    return abs(positions[list(names).index("gripper_to_arm")])


def test_the_real_cell_profile_refuses_what_the_arm_would_not_take(ros):
    """``kuka-cell sim`` in the real-cell profile as its own process: a gripper past its range, a twist past its
    turn rate, joints that leave the workspace box are refused and counted; an allowed twist held on for seconds
    turns the gripper no further than its range."""
    context, executor = ros
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    node = Node("stand_in_client", context=context)
    executor.add_node(node)
    states, joints = [], []
    node.create_subscription(CellState, contract.evaluation_topic(contract.CELL_STATE), states.append,
                             contract.LATCHED_QUEUE)
    node.create_subscription(JointState, contract.JOINT_STATES, joints.append, contract.RELIABLE)
    twist = node.create_publisher(TwistStamped, contract.TWIST_COMMAND, contract.RELIABLE)
    traj = node.create_publisher(JointTrajectory, contract.JOINT_TRAJECTORY, contract.RELIABLE)
    proc = subprocess.Popen([str(KUKA_CELL), "sim", "--ros-args", "-p", "profile:=real", "-p", "mode:=realtime",
                             "-p", "task:=reach", "-p", "layout:=free", "-p", "publish_images:=never", "-p",
                             "auto_reset:=false", "-p", "max_steps:=1000", "-p", "seed:=1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(executor, lambda: bool(joints) and bool(states) and traj.get_subscription_count() > 0
                          and twist.get_subscription_count() > 0, 60.0), "the simulator did not come up"
        q = dict(zip(joints[-1].name, joints[-1].position))
        # the arm turns about its base by 1.2 rad, away from x: the grasp point swings out to |y| > 0.4 m
        turned = {**{n: q[n] for n in COMMANDED_JOINTS}, "J0": q["J0"] + math.copysign(1.2, q["J0"])}
        wide = _trajectory(COMMANDED_JOINTS, [turned[n] for n in COMMANDED_JOINTS])
        wide.points[0].time_from_start.sec = 3  # slow enough for every joint's speed: only the box refuses it
        spun = TwistStamped()
        spun.twist.angular.z = 1e6
        bad = [(traj, wide), (twist, spun), (traj, _trajectory(["gripper_to_arm"], [50.0])),
               (traj, _trajectory(["gripper_to_arm"], [1e9]))]
        for k, (pub, msg) in enumerate(bad):  # each after an accepted one: each refusal's reason is logged
            pub.publish(msg)
            assert spin_until(executor, lambda k=k: states[-1].rejected_commands == k + 1, 10.0), \
                (k, states[-1].rejected_commands)
            twist.publish(TwistStamped())
        before = states[-1].rejected_commands
        allowed = TwistStamped()
        allowed.twist.angular.z = 6.0  # under the turn rate (2 pi rad/s): 0.6 rad a step
        deadline = len(joints) + 50  # about 5 s of 10 Hz steps: 30 rad if nothing stopped it
        while len(joints) < deadline:
            twist.publish(allowed)
            n = len(joints)
            spin_until(executor, lambda n=n: len(joints) > n, 2.0)
        worst = max(_bounded(m.name, m.position) for m in joints)
        assert worst <= GRIPPER_RANGE + 1e-3, worst
        assert spin_until(executor, lambda: states[-1].rejected_commands > before, 5.0)  # the turn past the range
    finally:
        proc.terminate()
        log = proc.communicate(timeout=30)[0]
    for why in ("past its range", "outside the workspace box", "past the gripper's turn rate"):
        assert why in log, log
