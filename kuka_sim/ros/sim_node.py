"""sim_node: the simulated cell as a ROS 2 node (thin: messages <-> numpy, the core does the rest).

Publishes the interface contract of docs/interfaces.md, all messages of one step with
one ``header.stamp`` (simulation time); steps once per ``gripper_shift`` (lockstep) or at
``rate_hz`` applying the latest command (realtime, with a watchdog). The node keeps the episodes,
the commands and the services; ``sim_publish`` its publishers, ``sim_commands`` the rules for
refusing a command, ``sim_world`` what differs between the worlds.
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features
from kuka_cell_msgs.srv import ResetCell, StepCell
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from cell_base import convert
from cell_base.params import ParamSpec, config_specs, problem
from cell_base.ros import contract
from cell_base.ros.contract import COMMANDS
from cell_base.ros.node import declare, parse_cli, run_node
from kuka_sim.cell import InvalidCommand
from kuka_sim.config import CONFIG_FIELDS, HELP_GROUPS, CellConfig, episode_success
from kuka_sim.ros.sim_commands import Intake, JointTarget, Position, clip_text, frame_problem, header_problem
from kuka_sim.ros.sim_publish import StepPublisher
from kuka_sim.ros.sim_world import SHIFT_TYPES, WORLDS, StateValues, cell_state_msg, features_msg, state_values
from kuka_sim.worlds import make_cell

__all__ = ["SPECS", "SimNode", "StateValues", "main"]
EVENT = {"success": EpisodeEvent.EVENT_SUCCEEDED, "failure": EpisodeEvent.EVENT_FAILED,
         "truncated": EpisodeEvent.EVENT_TRUNCATED}


NODE = "the node"
REALTIME = {"group": "realtime mode", "when": (("mode", ("realtime",)),)}
_CELL = config_specs(CellConfig, " (takes effect at the next reset)", HELP_GROUPS)
_NODE = [
    ParamSpec("profile", "sim", "sim: the whole contract; real: what a real cell publishes (cameras, joint_states, "
              "clock, tf), with the ground truth (cell_state, features, episode_events) under evaluation/ only, for "
              "an evaluator (docs/interfaces.md, \"The real-cell profile\")", choices=("sim", "real"), read_only=True,
              group=NODE),
    ParamSpec("mode", "lockstep", "lockstep: one step per command; realtime: steps at rate_hz applying the latest "
              "command", choices=("lockstep", "realtime"), read_only=True, group=NODE),
    ParamSpec("rate_hz", 10.0, "realtime mode: steps per second", min=0.1, max=1000.0, read_only=True, **REALTIME),
    ParamSpec("command_timeout", 0.5, "realtime mode: the arm holds still once the latest command is this old (s): "
              "a numbered command (step k) by its step, command_timeout * rate_hz steps after step k, so a command "
              "that DDS delivered late is stale however late; an unnumbered one (step 0) by its arrival",
              min=0.01, max=3600.0, **REALTIME),
    ParamSpec("seed", -1, "seed of the first episode (-1: random); episode k uses seed + k - 1", min=-1, max=2**62, group=NODE),
    ParamSpec("summary_period", 10.0, "realtime mode: seconds between one-line summaries in the log (rate, episode, "
              "rejected commands, holding)", min=0.1, max=3600.0, read_only=True, **REALTIME),
    ParamSpec("auto_reset", True, "start the next episode as soon as one ends", group=NODE),
    ParamSpec("world_frame", "world", "frame_id of poses and accepted frame of commands", group=NODE),
    ParamSpec("publish_images", "auto", "auto: render and publish camera images only while someone subscribes; "
              "always; never", choices=("auto", "always", "never"), group=NODE),
    ParamSpec("publish_tf", True, "publish the robot's links, the gripper, the blocks and the goal on tf at every "
              "step, the cameras' optical frames on tf_static and the robot's URDF on robot_description",
              read_only=True, group=NODE),
]
SPECS = [s for s in _CELL if s.group == "the cell"] + _NODE + [s for s in _CELL if s.group != "the cell"]
"""sim_node's parameters: the cell's settings (CellConfig) and the node's own, in ``--help``'s order."""


def _check_config(values: dict) -> str | None:
    try:
        CellConfig(**{k: values[k] for k in CONFIG_FIELDS})
    except ValueError as exc:
        return problem(exc)
    return None


class SimNode(Node):
    """The cell's simulator. See docs/interfaces.md for its topics, services and QoS."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        self.params = declare(self, SPECS, _check_config)
        p = self.params
        self.mode = p["mode"]
        self.config = CellConfig(**{k: p[k] for k in CONFIG_FIELDS})
        self.world = WORLDS[self.config.world]
        self.cell = make_cell(self.config)
        self.episode_id = 0
        self.time_offset = 0.0  # sim time of earlier episodes, so the clock never runs backwards
        self.intake = Intake(self.cell, self.world.standard_commands, p, self.get_logger())
        self.rejections, self.latest = self.intake.rejections, self.intake.latest
        self._steps_taken = 0
        self._stamp = (None, None)  # (simulation time, its builtin_interfaces/Time)
        self._terminal = None  # (CellState, Features, status) of an episode's last step, when auto_reset moved on
        self.publish = StepPublisher(self)
        self._take_commands()
        self._start_episode(None)
        if self.mode == "realtime":
            self.create_timer(1.0 / p["rate_hz"], self._tick)
            self._summary = (time.monotonic(), 0)  # (when, steps so far) of the last summary line
            self.create_timer(p["summary_period"], self._log_summary)
        self.get_logger().info(self.ready_line())

    def ready_line(self) -> str:
        """What this node serves, in one line: the world, the episode, the mode, the topics and services."""
        c, p = self.config, self.params
        rate = f" at {p['rate_hz']:g} Hz" if self.mode == "realtime" else " (one step per command)"
        real = p["profile"] == "real"
        truth = list(contract.EVALUATION_TOPICS) if real else list(contract.GROUND_TRUTH)
        cameras = [contract.camera_topic(cam.name) for cam in self.cell.cameras]
        topics = [contract.JOINT_STATES, contract.CLOCK] + (cameras if real else truth + cameras)
        commands = self.world.shift_topic + (f", {contract.TWIST_COMMAND}, {contract.JOINT_TRAJECTORY}"
                                             if self.world.standard_commands else "")
        return (f"ready: {c.world} world, {c.task}/{c.layout}{self.world.describe(c)}, {c.observation_space} "
                f"observations; {self.mode}{rate}; in {self.get_namespace()}: publishes {', '.join(topics)}"
                + (f"; the ground truth on {', '.join(truth)} only (real profile)" if real else "")
                + f"; takes {commands}; serves {contract.RESET_SERVICE}, {contract.STEP_SERVICE}")

    def _log_summary(self) -> None:
        """Realtime: one line per period, how it runs (steps, rate, episode, rejected commands, holding)."""
        now, steps = time.monotonic(), self.steps_taken
        (then, before), self._summary = self._summary, (now, steps)
        rate = (steps - before) / max(now - then, 1e-9)
        self.get_logger().info(f"realtime: {rate:.1f} steps/s; episode {self.episode_id}, step {self.cell.step_index}; "
                               f"{self.rejected} commands rejected; "
                               + ("holding still (no fresh command)" if self.holding else "driven by commands"))

    @property
    def holding(self) -> bool:
        """Realtime mode: whether the arm holds still because the latest command is older than the timeout."""
        return self.latest.holding

    @property
    def rejected(self) -> int:
        """Commands rejected since the node started (``cell_state.rejected_commands``)."""
        return self.rejections.count

    @property
    def last_rejection(self) -> str:
        """Why the latest rejected command was refused."""
        return self.rejections.last

    @property
    def resending(self) -> bool:
        """Whether the current step's images are still being sent again to a new camera subscriber."""
        return self.publish.resending

    @property
    def steps_taken(self) -> int:
        """Steps simulated since the node started, over all episodes."""
        return self._steps_taken

    def _take_commands(self) -> None:
        # KEEP_ALL: a burst of commands is queued, not overwritten, so every command is either applied
        # or rejected and counted (a depth-10 reader dropped ~94% of 200-command bursts without a trace)
        for topic, msg_type in SHIFT_TYPES.items():
            on = self._on_shift if topic == self.world.shift_topic else self._on_other_world
            self.create_subscription(msg_type, topic, on, COMMANDS)
        if self.world.standard_commands:  # a real arm's standard commands (the arm bridge's output)
            self.create_subscription(TwistStamped, contract.TWIST_COMMAND, self._on_twist, COMMANDS)
            self.create_subscription(JointTrajectory, contract.JOINT_TRAJECTORY, self._on_trajectory, COMMANDS)
        self.create_service(ResetCell, contract.RESET_SERVICE, self._on_reset)
        self.create_service(StepCell, contract.STEP_SERVICE, self._on_step)

    # -- episodes ---------------------------------------------------------------------------
    def _start_episode(self, request: ResetCell.Request | None) -> tuple[bool, str]:
        config, seed = self._episode_settings(request)
        if isinstance(config, str):
            return False, config
        if self.episode_id:
            self.time_offset += self.cell.sim_time + 0.01
        self.config = config
        self.cell.reset(seed=seed, **config.as_dict())
        self.episode_id += 1
        self.latest.new_episode(self._now())
        t = self.stamp()
        self._episode_stamp = (t.sec, t.nanosec)  # what an answer to an earlier episode's step is stamped before
        self.publish.goal_images()
        self.publish.model()
        self._publish_event(EpisodeEvent.EVENT_STARTED, "")
        self.publish.step()
        return True, ""

    def _episode_settings(self, request: ResetCell.Request | None) -> tuple[CellConfig | str, int | None]:
        """(the next episode's settings, its seed), from the parameters and a reset request; or (why not, None)."""
        p = self.params
        changes = {k: p[k] for k in CONFIG_FIELDS}
        seed = None
        if request is not None:
            for field in ("world", "task", "layout", "observation_space"):
                if getattr(request, field):
                    changes[field] = getattr(request, field)
            if request.tower_height:
                changes["tower_height"] = int(request.tower_height)
            if request.use_seed:
                seed = int(request.seed)
        try:
            config = CellConfig(**changes)
        except ValueError as exc:
            return problem(exc), None
        if config.world != self.config.world:
            return (f"this node simulates world {self.config.world!r}; start another sim_node with "
                    f"-p world:={config.world} for {config.world!r}"), None
        if seed is None:
            seed = p["seed"] + self.episode_id if p["seed"] >= 0 else None
        if seed is not None and not 0 <= seed < 2**63:
            return f"seed must be in [0, 2**63), got {seed}", None
        return config, seed

    def stamp(self):
        """The current step's stamp (one Time per simulation time; every message of a step shares it)."""
        t = self.time_offset + self.cell.sim_time
        if self._stamp[0] != t:
            self._stamp = (t, convert.to_time(t))
        return self._stamp[1]

    def _publish_event(self, event: int, reason: str) -> None:
        c = self.cell
        self.publish.event(EpisodeEvent(
            event=event, episode_id=self.episode_id, seed=c.seed, world=c.config.world, task=c.config.task,
            layout=c.config.layout, tower_height=c.config.tower_height, steps=c.step_index, reason=reason,
            success=self._succeeded(event),
            block_displacement=float(c.last.info.get("block_displacement", 0.0)) if c.last else 0.0))

    def _succeeded(self, event: int) -> bool:
        last = self.cell.last
        if event == EpisodeEvent.EVENT_STARTED or last is None:
            return False
        return episode_success(last.status, last.info.get("at_goal"))

    # -- this step, as values and messages ------------------------------------------------------
    def state_values(self) -> StateValues:
        """This step's CellState fields as plain values and arrays (one source for both encodings)."""
        return state_values(self.cell, self.world, self.params["world_frame"], self.episode_id, self.rejected)

    def cell_state(self) -> CellState:
        """This step's CellState message (for the step service; the topic gets ``cdr.cell_state``)."""
        return cell_state_msg(self.state_values(), self.stamp())

    def feature_values(self) -> tuple[str, np.ndarray]:
        """(space name, feature vector) of this step."""
        return self.world.features(self.cell)

    def features_msg(self) -> Features:
        """This step's Features message (for the step service; the topic gets ``cdr.features``)."""
        space, data = self.feature_values()
        return features_msg(space, data, self.cell.step_index, self.episode_id, self.stamp(), self.params["world_frame"])

    # -- commands -------------------------------------------------------------------------------
    def _position(self) -> Position:
        return Position(self.mode == "lockstep", self.episode_id, self._episode_stamp, self.cell.step_index,
                        self.params["world_frame"])

    def _on_other_world(self, msg) -> None:
        self.rejections.reject(f"{type(msg).__name__} sent to the {self.config.world} world (use "
                               f"{self.world.shift_topic})")

    def _on_shift(self, msg) -> None:
        shift, malformed = self.world.shift_of(msg)
        if why := malformed or header_problem(msg, self._position()):
            return self.rejections.reject(why)
        self._command(shift, msg.step)

    def _on_twist(self, msg: TwistStamped) -> None:
        """A Cartesian velocity (MoveIt Servo's input): velocity x the step period (1 / rate_hz) is one step's
        shift; unnumbered, so in realtime it ages by its arrival."""
        if why := frame_problem(msg.header.frame_id, self.params["world_frame"]):
            return self.rejections.reject(why)
        v, w = msg.twist.linear, msg.twist.angular
        if abs(w.x) > 0 or abs(w.y) > 0:
            return self.rejections.reject(f"angular velocity about x or y ({w.x:g}, {w.y:g}): the gripper only "
                                          "turns about z")
        if why := self.intake.limits.twist((v.x, v.y, v.z), w.z):
            return self.rejections.reject(why)
        self._command(np.array([v.x, v.y, v.z, w.z]) / self.params["rate_hz"], standard=True)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        """A joint trajectory controller's command: the named joints go to the last point's positions in one
        step (the cell checks the names, the values and the limits)."""
        if why := frame_problem(msg.header.frame_id, self.params["world_frame"]):
            return self.rejections.reject(why)
        if not msg.points:
            return self.rejections.reject("a joint trajectory without points")
        last = msg.points[-1]
        self._command(JointTarget(tuple(msg.joint_names), tuple(last.positions),
                                  last.time_from_start.sec + last.time_from_start.nanosec * 1e-9), standard=True)

    def _command(self, shift, step: int = 0, standard: bool = False) -> None:
        if why := self.intake.problem(shift, standard):
            return self.rejections.reject(why)
        if self.mode == "realtime":
            return self.intake.keep(shift, step, self._now())
        self.apply(shift)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def apply(self, shift) -> tuple[bool, str]:
        """One step: a shift (np.ndarray) or joint positions (JointTarget); (taken, why not)."""
        if self.cell.done:
            why = "the episode is over (auto_reset is false); call the reset service first"
            self.rejections.reject(why)
            return False, why
        try:
            if isinstance(shift, JointTarget):
                result = self.cell.step_joints(shift.names, shift.positions)
            else:
                result = self.cell.step(shift)
        except InvalidCommand as exc:
            self.rejections.reject(str(exc))
            return False, str(exc)
        self._steps_taken += 1
        self.rejections.accepted()
        self.publish.step()
        self._terminal = None
        if result.terminated or result.truncated:
            self._publish_event(EVENT[result.status], result.reason)
            if self.params["auto_reset"]:
                # the step service answers with the state this command produced, not the next episode's step 1
                self._terminal = (self.cell_state(), self.features_msg(), result.status)
                self._start_episode(None)
        return True, ""

    def _tick(self) -> None:
        if self.cell.done:  # (auto_reset false) waiting for a reset: the arm stands, its driver still reports it
            return self.publish.joint_states()
        self.apply(self.intake.for_tick(self._now()))

    # -- services ----------------------------------------------------------------------------------
    def _on_reset(self, request: ResetCell.Request, response: ResetCell.Response) -> ResetCell.Response:
        ok, why = self._start_episode(request)
        response.success, response.message = ok, clip_text(why, 300)
        if not ok:
            self.get_logger().warning(f"reset refused: {clip_text(why, 300)}")
        response.episode_id, response.seed, response.step = self.episode_id, self.cell.seed, self.cell.step_index
        response.stamp = self.stamp()
        return response

    def _on_step(self, request: StepCell.Request, response: StepCell.Response) -> StepCell.Response:
        if self.mode != "lockstep":
            response.success, response.message = False, "the step service works in lockstep mode only"
            return response
        msg = self.world.step_command(request)
        shift, malformed = self.world.shift_of(msg)
        if why := malformed or header_problem(msg, self._position()):
            self.rejections.reject(why)
            response.success, response.message = False, why
            response.state, response.features = self.cell_state(), self.features_msg()
            return response
        response.success, response.message = self.apply(shift)
        if self._terminal is not None:
            response.state, response.features, status = self._terminal
            self._terminal = None
            response.message = (f"the episode ended ({status}); auto_reset started episode {self.episode_id}, "
                                "now at step 1")
        else:
            response.state, response.features = self.cell_state(), self.features_msg()
        return response

    def destroy_node(self):
        self.intake.close()
        self.cell.close()
        return super().destroy_node()


DESCRIPTION = __doc__.split("\n\n")[0]


def main(args=None, prog="sim_node") -> int:
    ros_args = parse_cli(args, prog, DESCRIPTION, SPECS)
    return run_node(SimNode, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())
