"""The arm bridge's core (no rclpy): a gripper shift becomes a real arm's standard command, within the arm's
limits.

Every rule a real arm needs on this path is here, in this order: an emergency stop holds everything until it is
released; no command before the arm's joint states are known, nor while they are stale (stamped more than
``max_state_age`` from the node's clock, or none for ``state_timeout``): the arm then holds, once, and commands
resume on fresh state; a non-finite shift is refused; a shift that is not newer than the newest one sent (by
``header.stamp``, then ``step``) is dropped, unless its stamp starts a new timeline (``cell_base.timeline``: a
restarted agent or simulator) or it carries no order at all (stamp and step 0); the target is moved onto the
workspace box; the grasp point's speed, the gripper's turn rate and (joint output) every joint's speed are kept
under their limits by slowing the whole step, and the gripper's yaw joint within its range; no fresh shift for
``command_timeout`` gives zero motion. A refused or dropped shift moves nothing and is counted; a limited one is
sent within the limits and counted too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arm_bridge.config import BridgeConfig
from cell_base.timeline import jumped_back
from kuka_sim.arm_limits import JOINT_SPEED_LIMIT, gripper_bound
from kuka_sim.kinematics import ARM_JOINTS, COMMANDED_JOINTS, JOINT_LIMIT, YAW_JOINT, ArmModel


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


class Dropped(Refused):
    """Why a shift was not sent because it came out of order (late, or a repeat): counted apart."""


Order = tuple[tuple[int, int], int]
"""A shift's place in its timeline: (its ``header.stamp`` as (sec, nanosec), its ``step``)."""
UNORDERED: Order = ((0, 0), 0)


@dataclass
class BridgeCore:
    """See the module docstring. ``model`` is the arm's kinematics, set from its joint states."""

    config: BridgeConfig
    model: ArmModel
    estop: bool = False
    refused: int = 0
    dropped: int = 0
    limited: int = 0
    sent: int = 0
    timelines: int = 1
    _state: tuple[float, float] | None = None  # (stamp on the node's clock, arrival monotonic s) of joint_states
    _last_shift: float | None = None  # when the last accepted shift came (monotonic s)
    _zero_sent: bool = True
    _newest: Order | None = None  # the newest shift sent
    _last_positions: tuple[float, ...] = ()  # (trajectory) the last joint positions sent

    def joint_states(self, names, positions, stamp: float, arrival: float) -> None:
        """The arm's joint states, stamped ``stamp`` (s on the node's clock), arrived at ``arrival`` (monotonic s)."""
        self.model.set_joints(names, positions)
        self._state = (float(stamp), float(arrival))

    def state_problem(self, now: float, clock: float) -> str:
        """Why the arm's state is not known now (monotonic ``now``, the node's ``clock``), or ''."""
        if self._state is None:
            return "no joint_states yet: the arm's position is unknown"
        stamp, arrival = self._state
        c = self.config
        if now - arrival > c.state_timeout:
            return f"no joint_states for {now - arrival:.2f} s (state_timeout {c.state_timeout:g} s)"
        if abs(clock - stamp) > c.max_state_age:
            side = "before" if stamp < clock else "ahead of"
            return (f"stale joint_states: stamped {abs(clock - stamp):.2f} s {side} the node's clock (max_state_age "
                    f"{c.max_state_age:g} s)")
        return ""

    def command(self, shift, now: float, clock: float, order: Order = UNORDERED) -> Motion | Refused:
        """The motion for one gripper shift (dx, dy, dz, dyaw) at monotonic ``now`` and the node's ``clock``, or
        why it is refused (:class:`Dropped`: out of order)."""
        why = self._refusal(shift, now, clock)
        if why:
            self.refused += 1
            return Refused(why)
        if why := self._order_problem(order):
            self.dropped += 1
            return Dropped(why)
        motion = self._motion(np.asarray(shift, dtype=np.float64))
        self._last_shift, self._zero_sent = now, False
        self._newest = order if order != UNORDERED else self._newest
        self._last_positions = motion.positions
        self.sent += 1
        self.limited += bool(motion.limited)
        return motion

    def _order_problem(self, order: Order) -> str:
        if order == UNORDERED or self._newest is None:
            return ""
        if jumped_back(self._newest[0], order[0]):  # a restarted agent or simulator: a new timeline
            self._newest = None
            self.timelines += 1
            return ""
        if order <= self._newest:
            (sec, nsec), step = self._newest
            return (f"out of order: step {order[1]} stamped {order[0][0]}.{order[0][1]:09d} s is not newer than "
                    f"step {step} stamped {sec}.{nsec:09d} s, sent already")
        return ""

    def _refusal(self, shift, now: float, clock: float) -> str:
        if self.estop:
            return "emergency stop: held until it is released"
        if why := self.state_problem(now, clock):
            return why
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
        yaw_joint = float(self.model.joints()[YAW_JOINT])
        bound = gripper_bound(yaw_joint)
        turned = float(np.clip(yaw_joint - dyaw, -bound, bound))  # +dyaw about world z is -dyaw on the joint
        if turned != yaw_joint - dyaw:
            dyaw = yaw_joint - turned
            limits.append("gripper range")
        if c.output == "twist":
            return Motion(linear=tuple(map(float, step / period)), yaw_rate=dyaw / period, limited=", ".join(limits))
        return self._joint_motion(grasp + step, dyaw, limits)

    def _joint_motion(self, target: np.ndarray, dyaw: float, limits: list[str]) -> Motion:
        c = self.config
        now = self.model.joints()
        yaw = now[7] - dyaw  # +dyaw about world z is -dyaw about the gripper's joint, which points down
        q = np.clip(np.array(self.model.ik(target, yaw)), -JOINT_LIMIT, JOINT_LIMIT)
        dq = q - now[: len(ARM_JOINTS)]
        limit = np.minimum(c.max_joint_speed, JOINT_SPEED_LIMIT)
        slowest = float(np.min(limit * c.period / np.maximum(np.abs(dq), 1e-12)))  # the step's share each joint allows
        if slowest < 1.0:
            q = now[: len(ARM_JOINTS)] + dq * slowest
            limits.append("joint speed")
        return Motion(positions=(*map(float, q), float(yaw)), duration=c.period, limited=", ".join(limits))

    def hold(self, stale: bool = False) -> Motion:
        """Zero motion: a zero twist, or the arm's current joints (on ``stale`` state, the last joints sent: the
        target the arm's controller holds already, never a pose the arm may have left)."""
        self._zero_sent = True
        if self.config.output == "twist":
            return Motion(zero=True)
        positions = self._last_positions if stale else tuple(map(float, self.model.joints()))
        return Motion(positions=positions, duration=self.config.period, zero=True)

    def tick(self, now: float, clock: float) -> tuple[Motion | None, str]:
        """Zero motion, once, when the arm moves on state no longer known, or when the last shift is
        ``command_timeout`` old (once per silence); with why. (None, '') otherwise."""
        if self._zero_sent or self._last_shift is None:
            return None, ""
        if why := self.state_problem(now, clock):
            return self.hold(stale=True), why
        if now - self._last_shift >= self.config.command_timeout:
            return self.hold(), f"no shift for {self.config.command_timeout:g} s"
        return None, ""

    def set_estop(self, on: bool) -> Motion | None:
        """Engage (zero motion at once, returned) or release (None) the emergency stop."""
        changed, self.estop = on != self.estop, bool(on)
        if on and changed and self._state is not None:
            return self.hold(stale=True) if self._last_positions else self.hold()
        return None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return COMMANDED_JOINTS
