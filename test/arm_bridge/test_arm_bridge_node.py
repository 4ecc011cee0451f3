"""The arm bridge from outside: ``kuka-cell arm-bridge`` as its own process, driven over topics by this test's
node, which plays the arm (joint_states of a Kuka cell at its start) and the agent (gripper shifts)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped
from helpers import spin_until
from kuka_cell_msgs.msg import GripperShift
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from arm_bridge.config import BridgeConfig
from cell_base.ros import contract
from kuka_sim.config import CellConfig
from kuka_sim.kinematics import JOINT_LIMIT
from kuka_sim.worlds import make_cell

KUKA_CELL = Path(sys.executable).parent / "kuka-cell"
TIMEOUT = 0.3


class Arm:
    """This test's side: the arm's joint_states (20 Hz), the agent's shifts, the operator's emergency stop, and
    every command the bridge sends."""

    def __init__(self, ros, output: str):
        context, self.executor = ros
        from rclpy.node import Node

        self.node = Node("fake_arm", context=context)
        self.executor.add_node(self.node)
        with make_cell(CellConfig(task="reach", layout="free")) as cell:
            cell.reset(seed=2)
            names, pos, _ = cell.joint_state()
            self.grasp = cell.grasp_point().copy()
        self.joints = JointState(name=list(names), position=[float(p) for p in pos])
        self.state_age = 0.0  # how far behind the clock the joint_states are stamped (s); None: none are sent
        self._joint_pub = self.node.create_publisher(JointState, contract.JOINT_STATES, contract.RELIABLE)
        self.node.create_timer(0.05, self._publish_joints)
        self.shift = self.node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, contract.RELIABLE)
        self.estop = self.node.create_publisher(Bool, contract.EMERGENCY_STOP, contract.LATCHED)
        typ, topic = (TwistStamped, contract.TWIST_COMMAND) if output == "twist" else \
            (JointTrajectory, contract.JOINT_TRAJECTORY)
        self.got: list = []
        self.node.create_subscription(typ, topic, self.got.append, contract.RELIABLE)
        self.proc = subprocess.Popen([str(KUKA_CELL), "arm-bridge", "--ros-args", "-p", f"output:={output}", "-p",
                                      f"command_timeout:={TIMEOUT}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        assert spin_until(self.executor, lambda: self.shift.get_subscription_count() > 0
                          and self.node.count_publishers(topic) > 0, 60.0), "the bridge did not come up"
        # until the bridge has the arm's joint_states it refuses every shift: one sent command shows it has them
        for _ in range(50):
            if spin_until(self.executor, lambda: bool(self.got), 0.2):
                break
            self.send(0.0, 0.0, 0.0, 0.0)
        assert self.got, "the bridge sent nothing for 10 s: " + self.log()
        n = len(self.got)
        assert spin_until(self.executor, lambda: len(self.got) > n, TIMEOUT + 5.0), "no zero motion after the warm-up"
        self.got.clear()

    def _publish_joints(self) -> None:
        if self.state_age is not None:
            t = self.node.get_clock().now().nanoseconds * 1e-9 - self.state_age
            self.joints.header.stamp = Time(sec=int(t), nanosec=int((t - int(t)) * 1e9))
            self._joint_pub.publish(self.joints)

    def send(self, *d, step: int = 0, stamp: tuple[int, int] = (0, 0)) -> int:
        """Publish a shift; the number of commands received before it."""
        before = len(self.got)
        msg = GripperShift(step=step, dx=float(d[0]), dy=float(d[1]), dz=float(d[2]), dyaw=float(d[3]))
        msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
        self.shift.publish(msg)
        return before

    def next_command(self, before: int, timeout: float = 10.0):
        assert spin_until(self.executor, lambda: len(self.got) > before, timeout), "no command from the bridge"
        return self.got[before]

    def log(self) -> str:
        self.proc.terminate()
        return self.proc.communicate(timeout=20)[0]


def _moving(msg) -> bool:
    t = msg.twist
    return any(abs(v) > 0 for v in (t.linear.x, t.linear.y, t.linear.z, t.angular.z))


def test_the_twist_bridge_keeps_every_limit_and_stops_a_silent_agent(ros):
    arm, cfg = Arm(ros, "twist"), BridgeConfig()
    lo, hi = (np.array(b) for b in cfg.box)
    # a NaN shift is refused: the next good shift's twist is the first that comes
    before = arm.send(float("nan"), 0, 0, 0)
    arm.send(0.01, 0.0, 0.0, 0.0)
    first = arm.next_command(before)
    assert first.twist.linear.x == pytest.approx(0.1) and len(arm.got) == before + 1
    assert first.header.frame_id == "world"
    for shift in ((1e300, -1e300, 1e300, 1e300), (0.0, 0.0, -3.0, 0.0), (5.0, 0.0, 0.0, 0.0)):
        m = arm.next_command(arm.send(*shift))
        v = np.array([m.twist.linear.x, m.twist.linear.y, m.twist.linear.z])
        assert np.linalg.norm(v) <= cfg.max_speed + 1e-9 and abs(m.twist.angular.z) <= cfg.max_yaw_rate + 1e-9
        assert np.all(arm.grasp + v * cfg.period >= lo - 1e-9) and np.all(arm.grasp + v * cfg.period <= hi + 1e-9)
    # the agent goes quiet: zero motion within the timeout (and a little delivery)
    n = len(arm.got)
    assert spin_until(arm.executor, lambda: len(arm.got) > n, TIMEOUT + 1.0)
    assert not _moving(arm.got[n])
    # the emergency stop: zero motion at once, every shift refused while held, then released
    n = len(arm.got)
    arm.send(0.01, 0, 0, 0)
    arm.next_command(n)
    n = len(arm.got)
    arm.estop.publish(Bool(data=True))
    assert not _moving(arm.next_command(n))
    arm.send(0.02, 0, 0, 0)  # under the stop: never sent
    arm.estop.publish(Bool(data=False))
    for _ in range(50):  # (the release and the shifts travel on two topics: shift until one is sent again)
        if spin_until(arm.executor, lambda: any(m.twist.linear.y > 0.1 for m in arm.got), 0.2):
            break
        arm.send(0.0, 0.02, 0.0, 0.0)
    assert any(m.twist.linear.y == pytest.approx(0.2) for m in arm.got), "not released"
    assert not any(m.twist.linear.x == pytest.approx(0.2) for m in arm.got), "a shift under the stop was sent"
    log = arm.log()
    assert "refused shift: non-finite" in log and "emergency stop: engaged" in log and "released" in log, log


def test_the_trajectory_bridge_sends_joints_within_their_limits_and_holds_when_silent(ros):
    arm, cfg = Arm(ros, "trajectory"), BridgeConfig(output="trajectory")
    q0 = np.array(arm.joints.position[:7])
    m = arm.next_command(arm.send(0.5, -0.5, 0.5, 2.0))
    assert m.joint_names == ["J0", "J1", "J2", "J3", "J4", "J5", "J6", "gripper_to_arm"]
    q = np.array(m.points[0].positions[:7])
    assert np.all(np.abs(q) <= JOINT_LIMIT) and np.max(np.abs(q - q0)) <= cfg.max_joint_speed * cfg.period + 1e-9
    assert m.points[0].time_from_start.nanosec == pytest.approx(1e8, abs=1)
    hold = arm.next_command(len(arm.got), TIMEOUT + 1.0)  # silent: the arm's current joints
    np.testing.assert_allclose(hold.points[0].positions[:7], q0, atol=1e-9)
    arm.log()


def _motions(arm, before: int) -> int:
    return sum(_moving(m) for m in arm.got[before:])


@pytest.mark.parametrize("stale", ["stamped 100 s ago", "stopped"])
def test_the_bridge_never_moves_an_arm_on_state_it_no_longer_knows(ros, stale):
    arm = Arm(ros, "twist")
    n = len(arm.got)
    assert _moving(arm.next_command(arm.send(0.01, 0, 0, 0)))  # fresh state: the shift is sent
    if stale == "stopped":
        arm.state_age = None
        spin_until(arm.executor, lambda: False, 1.5)  # the case itself: joint_states stopped for 1.5 s
        assert arm.got and not _moving(arm.got[-1])
    else:
        arm.state_age = 100.0
        assert spin_until(arm.executor, lambda: len(arm.got) > n + 1 and not _moving(arm.got[-1]), 5.0)
    before = len(arm.got)
    for _ in range(10):
        arm.send(0.01, 0, 0, 0)
    assert not spin_until(arm.executor, lambda: _motions(arm, before) > 0, 1.0)
    assert _motions(arm, before) == 0
    arm.state_age = 0.0  # fresh state again: shifts are sent again
    for _ in range(50):
        arm.send(0.01, 0, 0, 0)
        if spin_until(arm.executor, lambda: _motions(arm, before) > 0, 0.2):
            break
    assert _motions(arm, before) > 0, "no shift sent on fresh joint_states"
    log = arm.log()
    if stale == "stopped":  # (the agent's silence held the arm first: each shift is refused)
        assert "refused shift: no joint_states for" in log and "shifts were refused in that burst" in log, log
    else:  # the arm moved when its state went stale: held at once, and said why
        assert "holding the arm: stale joint_states" in log and "fresh again" in log, log


def test_shifts_out_of_order_are_dropped_and_counted(ros):
    arm = Arm(ros, "twist")
    before = len(arm.got)
    for step in (10, 5, 11, 3, 12, 12, 1):
        arm.send(0.001 * step, 0, 0, 0, step=step, stamp=(50, 0))
    assert spin_until(arm.executor, lambda: _motions(arm, before) >= 3, 5.0)
    assert not spin_until(arm.executor, lambda: _motions(arm, before) > 3, 0.5)
    speeds = [round(m.twist.linear.x, 6) for m in arm.got[before:] if _moving(m)]
    assert speeds == [0.1, 0.11, 0.12], speeds  # steps 10, 11 and 12, each once
    arm.send(0.01, 0, 0, 0, step=1, stamp=(1, 0))  # 49 s back: a restarted agent's new timeline
    assert spin_until(arm.executor, lambda: _motions(arm, before) == 4, 5.0)
    log = arm.log()
    assert "refused shift: out of order: step 5" in log, log
