"""arm_bridge_node: gripper shifts to a real arm's standard commands, with the arm's safety limits.

Thin node: messages <-> numpy; every rule lives in ``arm_bridge.bridge`` (no rclpy). Subscribes
``gripper_shift`` (the agent's), ``joint_states`` (the arm's: stale or missing ones hold the arm) and
``emergency_stop`` (std_msgs/Bool, latched: true holds the arm until a false); publishes
``servo_node/delta_twist_cmds`` (geometry_msgs/TwistStamped, for MoveIt Servo) or
``joint_trajectory_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory, through the arm's inverse
kinematics), as ``output`` says. Remap either to the arm's own names.
"""
from __future__ import annotations

import time

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import TwistStamped
from kuka_cell_msgs.msg import GripperShift
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from arm_bridge.bridge import BridgeCore, Motion, Refused
from arm_bridge.config import BridgeConfig
from cell_base.params import config_specs, problem
from cell_base.ros import contract
from cell_base.ros.node import declare, parse_cli, run_node
from kuka_sim.kinematics import ArmModel

SPECS = config_specs(BridgeConfig)
TICK_S = 0.02
"""How often the command timeout is checked, s."""


def _check(values: dict) -> str | None:
    try:
        BridgeConfig(**values)
    except ValueError as exc:
        return problem(exc)
    return None


class ArmBridgeNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__("arm_bridge_node", **kwargs)
        self.config = BridgeConfig(**declare(self, SPECS, _check))
        self.core = BridgeCore(self.config, ArmModel(self.config.grasp_point))
        self._burst = 0
        self._holding = ""  # why the arm holds on its state, while it does
        if self.config.output == "twist":
            self.pub = self.create_publisher(TwistStamped, contract.TWIST_COMMAND, contract.RELIABLE)
        else:
            self.pub = self.create_publisher(JointTrajectory, contract.JOINT_TRAJECTORY, contract.RELIABLE)
        self.create_subscription(GripperShift, contract.GRIPPER_SHIFT, self._on_shift, contract.COMMANDS)
        self.create_subscription(JointState, contract.JOINT_STATES, self._on_joints, contract.RELIABLE)
        self.create_subscription(Bool, contract.EMERGENCY_STOP, self._on_estop, contract.LATCHED)
        # on the steady clock: with use_sim_time a stopped simulator stops ROS time, never these checks
        self.create_timer(TICK_S, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"ready: {contract.GRIPPER_SHIFT} -> {self.pub.topic_name} ({self.config.output}, "
                               f"{self.config.period:g} s a shift); at most {self.config.max_speed:g} m/s, zero "
                               f"motion after {self.config.command_timeout:g} s without a shift or "
                               f"{self.config.state_timeout:g} s without joint_states; "
                               f"{contract.EMERGENCY_STOP} holds")

    def _clock_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_joints(self, msg: JointState) -> None:
        stamp = msg.header.stamp
        self.core.joint_states(msg.name, msg.position, stamp.sec + stamp.nanosec * 1e-9, time.monotonic())
        if self._holding and not self.core.state_problem(time.monotonic(), self._clock_now()):
            self.get_logger().info(f"joint_states are fresh again: shifts are sent again (held: {self._holding})")
            self._holding = ""

    def _on_shift(self, msg: GripperShift) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.config.frame:
            return self._refused(Refused(f"frame_id {msg.header.frame_id[:64]!r} is not {self.config.frame!r}"))
        order = ((msg.header.stamp.sec, msg.header.stamp.nanosec), msg.step)
        out = self.core.command([msg.dx, msg.dy, msg.dz, msg.dyaw], time.monotonic(), self._clock_now(), order)
        if isinstance(out, Refused):
            return self._refused(out)
        if self._burst > 1:
            self.get_logger().info(f"{self._burst} shifts were refused in that burst")
        self._burst = 0
        self._holding = ""  # why the arm holds on its state, while it does
        self._send(out)

    def _refused(self, why: str) -> None:
        self._burst += 1
        if self._burst == 1:
            self.get_logger().warning(f"refused shift: {why} (further refusals are counted until one is sent)")

    def _on_estop(self, msg: Bool) -> None:
        was = self.core.estop
        zero = self.core.set_estop(msg.data)
        if zero is not None:
            self._send(zero)
        if msg.data != was:
            self.get_logger().warning("emergency stop: engaged, the arm holds" if msg.data
                                      else "emergency stop: released")

    def _tick(self) -> None:
        now = time.monotonic()
        zero, why = self.core.tick(now, self._clock_now())
        if zero is not None:
            self._send(zero)
        if zero is not None and (state := self.core.state_problem(now, self._clock_now())) and not self._holding:
            self._holding = state
            self.get_logger().warning(f"holding the arm: {why}")

    def _send(self, m: Motion) -> None:
        if self.config.output == "twist":
            msg = TwistStamped()
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = m.linear
            msg.twist.angular.z = m.yaw_rate
        else:
            secs = int(m.duration)
            msg = JointTrajectory(joint_names=list(self.core.joint_names), points=[JointTrajectoryPoint(
                positions=list(m.positions), time_from_start=Duration(sec=secs, nanosec=int((m.duration - secs) * 1e9)))])
        msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), self.config.frame
        self.pub.publish(msg)

    def destroy_node(self):
        self.core.model.close()
        return super().destroy_node()


DESCRIPTION = __doc__.split("\n\n")[0]


def main(args=None, prog="arm_bridge_node") -> int:
    ros_args = parse_cli(args, prog, DESCRIPTION, SPECS)
    return run_node(ArmBridgeNode, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())
