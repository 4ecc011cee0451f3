"""The arm bridge's core (no rclpy): a gripper shift becomes a real arm's standard command, within the arm's
limits.

Every rule a real arm needs on this path is here, in this order: an emergency stop holds everything until it is
released; no command before the arm's joint states are known; a non-finite shift is refused; the target is moved
onto the workspace box; the grasp point's speed, the gripper's turn rate and (joint output) every joint's speed
are kept under their limits by slowing the whole step; no fresh shift for ``command_timeout`` gives zero motion.
A refused shift moves nothing and is counted; a limited one is sent within the limits and counted too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arm_bridge.config import BridgeConfig
from kuka_sim.kinematics import ARM_JOINTS, COMMANDED_JOINTS, JOINT_LIMIT, ArmModel


@dataclass(frozen=True)
class Motion:
    """One command for the arm: a twist (``linear`` m/s, ``yaw_rate`` rad/s about world z) or joint positions
    (``positions`` of ``COMMANDED_JOINTS``, reached after ``duration`` s). ``zero``: the arm is to stop."""

    linear: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate: float = 0.0
    positions: tuple[float, ...] = ()
    duration: float = 0.0
    zero: bool = False
    limited: str = ""
    """What was limited, if anything (the workspace, a speed)."""


class Refused(str):
    """Why a shift was not sent."""


@dataclass
class BridgeCore:
    """See the module docstring. ``model`` is the arm's kinematics, set from its joint states."""

    config: BridgeConfig
    model: ArmModel
    estop: bool = False
    refused: int = 0
    limited: int = 0
    sent: int = 0
    _joints_known: bool = False
    _last_shift: float | None = None  # when the last accepted shift came (monotonic s)
    _zero_sent: bool = True

    def joint_states(self, names, positions) -> None:
        self.model.set_joints(names, positions)
        self._joints_known = True

    def command(self, shift, now: float) -> Motion | Refused:
        """The motion for one gripper shift (dx, dy, dz, dyaw), or why it is refused."""
        why = self._refusal(shift)
        if why:
            self.refused += 1
            return Refused(why)
        motion = self._motion(np.asarray(shift, dtype=np.float64))
        self._last_shift, self._zero_sent = now, False
        self.sent += 1
        self.limited += bool(motion.limited)
        return motion

    def _refusal(self, shift) -> str:
        if self.estop:
            return "emergency stop: held until it is released"
        if not self._joints_known:
            return "no joint_states yet: the arm's position is unknown"
        try:
            arr = np.asarray(shift, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            return f"not a shift: {shift!r}"
        if arr.size != 4 or not np.all(np.isfinite(arr)):
            return f"non-finite or malformed shift: {arr.tolist()}"
        return ""

    def _motion(self, shift: np.ndarray) -> Motion:
        c, period = self.config, self.config.period
        grasp = self.model.grasp()
        lo, hi = (np.array(b) for b in c.box)
        target = np.clip(grasp + shift[:3], lo, hi)
        limits = ["workspace"] if not np.allclose(target, grasp + shift[:3]) else []
        step = target - grasp
        speed = float(np.linalg.norm(step)) / period
        if speed > c.max_speed:
            step *= c.max_speed / speed
            limits.append("speed")
        dyaw = float(np.mod(shift[3] + math.pi, 2.0 * math.pi) - math.pi)
        if abs(dyaw) > c.max_yaw_rate * period:
            dyaw = math.copysign(c.max_yaw_rate * period, dyaw)
            limits.append("turn rate")
        if c.output == "twist":
            return Motion(linear=tuple(map(float, step / period)), yaw_rate=dyaw / period, limited=", ".join(limits))
        return self._joint_motion(grasp + step, dyaw, limits)

    def _joint_motion(self, target: np.ndarray, dyaw: float, limits: list[str]) -> Motion:
        c = self.config
        now = self.model.joints()
        yaw = now[7] - dyaw  # +dyaw about world z is -dyaw about the gripper's joint, which points down
        q = np.clip(np.array(self.model.ik(target, yaw)), -JOINT_LIMIT, JOINT_LIMIT)
        dq = q - now[: len(ARM_JOINTS)]
        fastest = float(np.max(np.abs(dq))) / c.period
        if fastest > c.max_joint_speed:
            q = now[: len(ARM_JOINTS)] + dq * (c.max_joint_speed / fastest)
            limits.append("joint speed")
        return Motion(positions=(*map(float, q), float(yaw)), duration=c.period, limited=", ".join(limits))

    def hold(self) -> Motion:
        """Zero motion: a zero twist, or the arm's current joints."""
        self._zero_sent = True
        if self.config.output == "twist":
            return Motion(zero=True)
        return Motion(positions=tuple(map(float, self.model.joints())), duration=self.config.period, zero=True)

    def timed_out(self, now: float) -> Motion | None:
        """Zero motion once the last shift is ``command_timeout`` old (once per silence), else None."""
        if self._zero_sent or self._last_shift is None or now - self._last_shift < self.config.command_timeout:
            return None
        return self.hold() if self._joints_known else None

    def set_estop(self, on: bool) -> Motion | None:
        """Engage (zero motion at once, returned) or release (None) the emergency stop."""
        changed, self.estop = on != self.estop, bool(on)
        if on and changed and self._joints_known:
            return self.hold()
        return None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return COMMANDED_JOINTS
