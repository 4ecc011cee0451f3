"""sim_node's commands: what a command is, why one is refused, and the rejection count and its log lines.

A command is a shift (a numpy vector: ``gripper_shift``, ``joint_shift``, a twist) or joint positions
(:class:`JointTarget`: a joint trajectory's last point). :func:`header_problem` says why a command's
header rules it out (another frame, an earlier episode, a step answered already or not yet taken);
:class:`Rejections` counts the refused ones and logs the first of each burst.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kuka_sim.arm_limits import ArmGuard, Now
from kuka_sim.cell import InvalidCommand
from kuka_sim.kinematics import COMMANDED_JOINTS


@dataclass(frozen=True)
class JointTarget:
    """A joint command: the joints' names, their target positions and when they are to be reached (s; 0: in one
    step)."""

    names: tuple[str, ...]
    positions: tuple[float, ...]
    duration: float = 0.0


class Expected(str):
    """Why a command was rejected, where that is a normal event: it answers a step of an episode that a reset
    ended while the answer was on its way, or (lockstep) it repeats the answer to a step already taken (a lockstep
    agent sends its last answer again when its command topic gains a subscriber, which a restarted simulator needs
    and any other new subscriber, a recorder say, makes a duplicate of). Counted in ``rejected_commands`` like any
    rejection, logged at debug level only."""


def clip_text(text: str, limit: int = 64) -> str:
    """``text`` cut to ``limit`` characters for logs and replies (a client may send 100,000 of them)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def frame_problem(frame: str, world_frame: str) -> str | None:
    """Why a command in ``frame`` is refused (an empty frame means the world frame), or None."""
    if frame and frame != world_frame:
        return f"frame_id {clip_text(frame)!r} is not {world_frame!r}"
    return None


@dataclass(frozen=True)
class Position:
    """Where the cell is, for judging a numbered command: its mode, episode, the episode's first stamp, the step."""

    lockstep: bool
    episode_id: int
    episode_stamp: tuple[int, int]
    step: int
    world_frame: str


def header_problem(msg, at: Position) -> str | None:
    """Why a numbered command (``GripperShift``, ``JointShift``) is refused by its header and step, or None."""
    if why := frame_problem(msg.header.frame_id, at.world_frame):
        return why
    stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
    if msg.step and stamp != (0, 0) and stamp < at.episode_stamp:
        # stamped with an observation from before this episode began: its step number means another step here
        return Expected(f"it answers step {msg.step} of an earlier episode (stamped {stamp[0]}."
                        f"{stamp[1]:09d} s, before episode {at.episode_id} began)")
    if at.lockstep and 0 < msg.step < at.step:
        return Expected(f"step index {msg.step} was answered already (current observation is {at.step})")
    if msg.step > at.step:
        return f"future step index {msg.step} (current observation is {at.step})"
    return None


class CommandLimits:
    """The arm's limits (``kuka_sim.arm_limits``) on sim_node's commands: on a real arm's standard commands
    (twist, joint trajectory) always, and in the real-cell profile on the shift command too, since there the
    simulator plays the arm a bridge or an agent drives."""

    def __init__(self, cell, rate_hz: float, real: bool):
        self.cell, self.period, self.real = cell, 1.0 / rate_hz, real
        self.guard = ArmGuard(cell.config.grasp_point)

    @staticmethod
    def twist(linear, yaw_rate: float) -> str | None:
        return ArmGuard.twist(linear, yaw_rate)

    def problem(self, command, standard: bool) -> str | None:
        """Why ``command`` (a shift vector or a JointTarget) is past the arm's limits, or None."""
        if not (standard or self.real):
            return None
        now = Now(np.asarray(self.cell.joint_state()[1][:len(COMMANDED_JOINTS)], dtype=np.float64), self.period)
        if not isinstance(command, JointTarget):
            return self.guard.turn(float(command[3]), now)
        try:
            targets = self.cell.joint_targets(list(command.names), command.positions)
        except InvalidCommand as exc:
            return str(exc)
        self.guard.model.grasp_point = self.cell.config.grasp_point
        return self.guard.joints(targets, now, command.duration)

    def close(self) -> None:
        self.guard.close()


class Rejections:
    """The refused commands: how many, the latest reason, one warning per burst (``Expected`` ones at debug)."""

    def __init__(self, logger):
        self.logger = logger
        self.count = 0
        self.last = ""  # why the latest rejected command was refused
        self._burst = 0

    def reject(self, why: str) -> None:
        self.count += 1
        self.last = why
        if isinstance(why, Expected):  # normal: see Expected
            return self.logger.debug(f"rejected command: {why}")
        self._burst += 1
        if self._burst == 1:
            self.logger.warning(f"rejected command: {why} (further rejections are counted until a command "
                                "is accepted; see cell_state.rejected_commands)")

    def accepted(self) -> None:
        if self._burst > 1:
            self.logger.info(f"{self._burst} commands were rejected in that burst")
        self._burst = 0


class LatestCommand:
    """Realtime mode: the latest accepted command, which every tick applies until it is ``command_timeout``
    old; then the arm holds still (the watchdog) until a fresh one comes."""

    def __init__(self, rate_hz: float, timeout, logger):
        self.rate_hz, self.timeout, self.logger = rate_hz, timeout, logger  # timeout: () -> seconds (a parameter)
        self.latest = None  # (shift, arrival time, step it answers or 0)
        self.holding = False
        self.episode_t0 = 0.0

    def new_episode(self, now: float) -> None:
        """The last episode's command does not drive this one; its first command has until the timeout."""
        self.latest, self.episode_t0 = None, now

    def stale(self, step: int, current: int) -> bool:
        """Whether a command answering observation ``step`` of this episode is older than ``command_timeout``,
        counted in steps at ``rate_hz`` (so a late delivery does not make it new)."""
        return (current - step) / self.rate_hz > self.timeout()

    def keep(self, shift, step: int, now: float) -> None:
        self.latest = (shift, now, step)

    def drop(self) -> None:
        """The latest command no longer holds (the arm's limits refuse it now): the arm holds still."""
        self.latest = None

    def for_tick(self, now: float, current: int, hold):
        """The command this tick applies: the latest while it is fresh, else ``hold`` (and the watchdog says so
        once)."""
        latest = self.latest
        if latest is not None and (not self.stale(latest[2], current) if latest[2]
                                   else now - latest[1] <= self.timeout()):
            if self.holding:
                self.logger.info("commands resumed")
                self.holding = False
            return latest[0]
        if not self.holding and (latest is not None or now - self.episode_t0 > self.timeout()):
            # (an episode's first steps before its first command hold still too, but are no watchdog timeout)
            self.logger.warning(f"watchdog: no command for {self.timeout()} s; holding still")
            self.holding = True
        return hold


class Intake:
    """sim_node's commands between their arrival and the cell: the arm's limits (Kuka world), the realtime
    mode's latest command and its watchdog, and the rejections. ``params`` are sim_node's (read when used)."""

    def __init__(self, cell, standard_commands: bool, params: dict, logger):
        self.cell, self.params = cell, params
        self.rejections = Rejections(logger)
        self.latest = LatestCommand(params["rate_hz"], lambda: params["command_timeout"], logger)
        self.limits = CommandLimits(cell, params["rate_hz"], params["profile"] == "real") if standard_commands else None

    def problem(self, command, standard: bool) -> str | None:
        """Why a command is past the arm's limits, or None."""
        return None if self.limits is None else self.limits.problem(command, standard)

    def keep(self, command, step: int, now: float) -> None:
        """Realtime: check a command and keep it as the one the next ticks apply."""
        if isinstance(command, JointTarget):
            try:
                self.cell.joint_targets(list(command.names), command.positions)
            except InvalidCommand as exc:
                return self.rejections.reject(str(exc))
        elif not np.all(np.isfinite(command)):
            return self.rejections.reject(f"non-finite shift {command.tolist()}")
        current = self.cell.step_index
        if step and self.latest.stale(step, current):
            return self.rejections.reject(
                f"stale command: it answers step {step}, {current - step} steps ago (command_timeout "
                f"{self.params['command_timeout']:g} s at rate_hz {self.params['rate_hz']:g})")
        self.rejections.accepted()
        self.latest.keep(command, step, now)

    def for_tick(self, now: float):
        """Realtime: the command this tick applies (zero shift: hold still)."""
        hold = np.zeros(self.cell.action_size)
        command = self.latest.for_tick(now, self.cell.step_index, hold)
        if command is not hold and self.limits is not None and self.limits.real \
                and (why := self.limits.problem(command, True)):
            # the arm moved since the command came: applied again, it would pass a limit
            self.rejections.reject(why)
            self.latest.drop()
            return hold
        return command

    def close(self) -> None:
        if self.limits is not None:
            self.limits.close()
