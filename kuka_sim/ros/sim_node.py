"""sim_node: the simulated cell as a ROS 2 node (thin: messages <-> numpy, the core does the rest).

Publishes the interface contract of docs/interfaces.md, all messages of one step with
one ``header.stamp`` (simulation time); steps once per ``gripper_shift`` (lockstep) or at
``rate_hz`` applying the latest command (realtime, with a watchdog).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import TwistStamped
from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features, GripperShift, JointShift
from kuka_cell_msgs.srv import ResetCell, StepCell
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory

from cell_base import cdr, convert
from cell_base.params import ParamSpec, busy_wait_spec, config_specs, problem
from cell_base.ros import contract
from cell_base.ros.contract import COMMANDS, EVENTS, LATCHED, RELIABLE
from cell_base.ros.node import declare, parse_cli, run_node
from kuka_sim.cell import InvalidCommand
from kuka_sim.config import CONFIG_FIELDS, CellConfig, episode_success
from kuka_sim.frames import optical_frame
from kuka_sim.reacher import fingertip
from kuka_sim.worlds import make_cell

_NO_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
# lockstep: after a new camera subscriber, the current step's images go out again this long (s) after the first
# time, while the step lasts (the subscriber's side may match this writer later than this side matched it)
RESEND_AFTER_S = (0.1, 0.3, 1.0, 3.0)
EVENT = {"success": EpisodeEvent.EVENT_SUCCEEDED, "failure": EpisodeEvent.EVENT_FAILED,
         "truncated": EpisodeEvent.EVENT_TRUNCATED}


SPECS = config_specs(CellConfig, " (takes effect at the next reset)") + [
    ParamSpec("profile", "sim", "sim: the whole contract; real: what a real cell publishes (cameras, joint_states, "
              "clock, tf), with the ground truth (cell_state, features, episode_events) under evaluation/ only, for "
              "an evaluator (docs/interfaces.md, \"The real-cell profile\")", choices=("sim", "real"), read_only=True),
    ParamSpec("mode", "lockstep", "lockstep: one step per command; realtime: steps at rate_hz applying the latest "
              "command", choices=("lockstep", "realtime"), read_only=True),
    ParamSpec("rate_hz", 10.0, "realtime mode: steps per second", min=0.1, max=1000.0, read_only=True),
    ParamSpec("command_timeout", 0.5, "realtime mode: the arm holds still once the latest command is this old (s): "
              "a numbered command (step k) by its step, command_timeout * rate_hz steps after step k, so a command "
              "that DDS delivered late is stale however late; an unnumbered one (step 0) by its arrival",
              min=0.01, max=3600.0),
    ParamSpec("seed", -1, "seed of the first episode (-1: random); episode k uses seed + k - 1", min=-1, max=2**62),
    ParamSpec("summary_period", 10.0, "realtime mode: seconds between one-line summaries in the log (rate, episode, "
              "rejected commands, holding)", min=0.1, max=3600.0, read_only=True),
    ParamSpec("auto_reset", True, "start the next episode as soon as one ends"),
    ParamSpec("world_frame", "world", "frame_id of poses and accepted frame of commands"),
    ParamSpec("publish_images", "auto", "auto: render and publish camera images only while someone subscribes; "
              "always; never", choices=("auto", "always", "never")),
    ParamSpec("publish_tf", True, "publish the robot's links, the gripper, the blocks and the goal on tf at every "
              "step, the cameras' optical frames on tf_static and the robot's URDF on robot_description",
              read_only=True),
    busy_wait_spec("the next command (lockstep)"),
]


def _check_config(values: dict) -> str | None:
    try:
        CellConfig(**{k: values[k] for k in CONFIG_FIELDS})
    except ValueError as exc:
        return problem(exc)
    return None


@dataclass
class StateValues:
    """The fields of a CellState as plain values; poses as arrays [x, y, z, qx, qy, qz, qw]."""

    frame_id: str
    step: int
    episode_id: int
    seed: int
    world: str
    task: str
    layout: str
    tower_height: int
    goal: np.ndarray
    joint_positions: np.ndarray
    status: int
    status_reason: str
    reward: float
    rejected_commands: int
    gripper_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    gripper_yaw: float = 0.0
    block_poses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 7)))
    goal_block: int = -1
    grasped: bool = False
    block_displacement: float = 0.0


@dataclass(frozen=True)
class JointTarget:
    """A joint command: the joints' names and their target positions."""

    names: tuple[str, ...]
    positions: tuple[float, ...]


class Expected(str):
    """Why a command was rejected, where that is a normal event: it answers a step of an episode that a reset
    ended while the answer was on its way, or (lockstep) it repeats the answer to a step already taken (a lockstep
    agent sends its last answer again when its command topic gains a subscriber, which a restarted simulator needs
    and any other new subscriber, a recorder say, makes a duplicate of). Counted in ``rejected_commands`` like any
    rejection, logged at debug level only."""


class SimNode(Node):
    """The cell's simulator. See docs/interfaces.md for its topics, services and QoS."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        self.params = declare(self, SPECS, _check_config)
        p = self.params
        self.mode = p["mode"]
        self.fast_spin = self.mode == "lockstep"  # cell_base.ros.fast_spin: commands straight from the wait set
        self.busy_wait = p["busy_wait_us"] * 1e-6  # (read by cell_base.ros.node.spin)
        self.config = CellConfig(**{k: p[k] for k in CONFIG_FIELDS})
        self.cell = make_cell(self.config)
        self.episode_id = 0
        self.time_offset = 0.0  # sim time of earlier episodes, so the clock never runs backwards
        self.rejected = 0
        self._steps_taken = 0
        self.last_rejection = ""  # why the latest rejected command was refused
        self._burst = 0
        self._latest = None  # realtime: (shift vector, arrival time, step it answers or 0)
        self._holding = False
        self._infos = {}  # (camera, image size) -> serialized CameraInfo, built once
        self._image_prefixes = {}  # (camera, height, width) -> cdr.image_prefix
        self._stamp = (None, None)  # (simulation time, its builtin_interfaces/Time)
        self._terminal = None  # (CellState, Features, status) of an episode's last step, when auto_reset moved on
        self._resend = (None, [])  # ((episode, step) whose images go out again, when: monotonic times)
        self._resend_timer = None
        self._make_interfaces()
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
        commands = contract.COMMAND[c.world] + (f", {contract.TWIST_COMMAND}, {contract.JOINT_TRAJECTORY}"
                                                if c.world == "kuka" else "")
        return (f"ready: {c.world} world, {c.task}/{c.layout}" + (f", tower of {c.tower_height}" if c.world == "kuka"
                                                                    else "")
                + f", {c.observation_space} observations; {self.mode}{rate}; in {self.get_namespace()}: publishes "
                f"{', '.join(topics)}" + (f"; the ground truth on {', '.join(truth)} only (real profile)" if real
                                          else "") + f"; takes {commands}; serves {contract.RESET_SERVICE}, "
                f"{contract.STEP_SERVICE}")

    def _log_summary(self) -> None:
        """Realtime: one line per period, how it runs (steps, rate, episode, rejected commands, holding)."""
        now, steps = time.monotonic(), self.steps_taken
        (then, before), self._summary = self._summary, (now, steps)
        rate = (steps - before) / max(now - then, 1e-9)
        self.get_logger().info(f"realtime: {rate:.1f} steps/s; episode {self.episode_id}, step {self.cell.step_index}; "
                               f"{self.rejected} commands rejected; "
                               + ("holding still (no fresh command)" if self._holding else "driven by commands"))

    @property
    def holding(self) -> bool:
        """Realtime mode: whether the arm holds still because the latest command is older than the timeout."""
        return self._holding

    # -- interfaces -----------------------------------------------------------------------
    def _publisher(self, msg_type, topic: str, qos: QoSProfile):
        # No QoS-event handlers on the publishers: rclpy's default ones (two per publisher) are
        # waitables that every executor iteration walks, which costs ~85 us of each lockstep step.
        # A subscriber with incompatible QoS or type is still reported, by the subscriber's own
        # default handlers; the command subscriptions keep theirs.
        return self.create_publisher(msg_type, topic, qos, event_callbacks=_NO_EVENTS)

    def _make_interfaces(self) -> None:
        pub = self._publisher
        self.pub_joints = pub(convert.JointState, contract.JOINT_STATES, RELIABLE)
        self.pub_clock = pub(Clock, contract.CLOCK, RELIABLE)
        # latched: an agent that subscribes after the simulator still gets the current step
        real = self.params["profile"] == "real"
        truth = contract.evaluation_topic if real else str
        self.pub_state = pub(CellState, truth(contract.CELL_STATE), LATCHED)
        self.pub_features = pub(Features, truth(contract.FEATURES), LATCHED)
        self.pub_events = pub(EpisodeEvent, truth(contract.EPISODE_EVENTS), EVENTS)
        self.pub_images, self.pub_info, self.pub_goal = {}, {}, {}
        for cam in self.cell.cameras:
            # lockstep: a camera subscriber that joins between steps gets the current step's images (one
            # "matched" event handler per camera; measured: a 0.2 s polling timer cost 8% of lockstep speed)
            events = (PublisherEventCallbacks(matched=self._on_camera_matched, use_default_callbacks=False)
                      if self.mode == "lockstep" else _NO_EVENTS)
            self.pub_images[cam.name] = self.create_publisher(convert.Image, contract.camera_topic(cam.name),
                                                              contract.SENSOR, event_callbacks=events)
            self.pub_info[cam.name] = pub(convert.CameraInfo, contract.camera_info_topic(cam.name), contract.SENSOR)
            self.pub_goal[cam.name] = pub(convert.Image, contract.goal_image_topic(cam.name), LATCHED)
        if self.params["publish_tf"]:
            self.pub_tf = pub(TFMessage, contract.TF, contract.TF_QOS)
            # real profile: tf holds the arm's links only; the world's frames (goal, blocks) are ground truth
            self.pub_tf_truth = pub(TFMessage, truth(contract.TF), contract.TF_QOS) if real else None
            self.pub_tf_static = pub(TFMessage, contract.TF_STATIC, LATCHED)
            self.pub_description = pub(String, contract.ROBOT_DESCRIPTION, LATCHED)
            self._model_of = None  # the render_mesh whose URDF robot_description holds
        # KEEP_ALL: a burst of commands is queued, not overwritten, so every command is either applied
        # or rejected and counted (a depth-10 reader dropped ~94% of 200-command bursts without a trace)
        self.create_subscription(GripperShift, contract.GRIPPER_SHIFT, self._on_gripper_shift, COMMANDS)
        self.create_subscription(JointShift, contract.JOINT_SHIFT, self._on_joint_shift, COMMANDS)
        if self.cell.world == "kuka":  # a real arm's standard commands (the arm bridge's output)
            self.create_subscription(TwistStamped, contract.TWIST_COMMAND, self._on_twist, COMMANDS)
            self.create_subscription(JointTrajectory, contract.JOINT_TRAJECTORY, self._on_trajectory, COMMANDS)
        self.create_service(ResetCell, contract.RESET_SERVICE, self._on_reset)
        self.create_service(StepCell, contract.STEP_SERVICE, self._on_step)

    # -- episodes ---------------------------------------------------------------------------
    def _start_episode(self, request: ResetCell.Request | None) -> tuple[bool, str]:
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
            return False, problem(exc)
        if config.world != self.config.world:
            return False, (f"this node simulates world {self.config.world!r}; start another sim_node with "
                           f"-p world:={config.world} for {config.world!r}")
        if seed is None:
            seed = p["seed"] + self.episode_id if p["seed"] >= 0 else None
        if seed is not None and not 0 <= seed < 2**63:
            return False, f"seed must be in [0, 2**63), got {seed}"
        if self.episode_id:
            self.time_offset += self.cell.sim_time + 0.01
        self.config = config
        self.cell.reset(seed=seed, **config.as_dict())
        self.episode_id += 1
        self._latest = None  # realtime: the last episode's command does not drive this one
        self._episode_t0 = self.get_clock().now().nanoseconds * 1e-9  # its first command has until timeout after
        t = self.stamp()
        self._episode_stamp = (t.sec, t.nanosec)  # what an answer to an earlier episode's step is stamped before
        self._publish_goal()
        self._publish_model()
        self._publish_event(EpisodeEvent.EVENT_STARTED, "")
        self._publish_step()
        return True, ""

    def stamp(self):
        """The current step's stamp (one Time per simulation time; every message of a step shares it)."""
        t = self.time_offset + self.cell.sim_time
        if self._stamp[0] != t:
            self._stamp = (t, convert.to_time(t))
        return self._stamp[1]

    # -- publishing ---------------------------------------------------------------------------
    def _images_wanted(self) -> bool:
        mode = self.params["publish_images"]
        if mode != "auto":
            return mode == "always"
        return any(pub.get_subscription_count() > 0 for pub in self.pub_images.values())

    def _camera_info(self, cam) -> bytes:
        """The camera's serialized CameraInfo, built once per camera and image size (only the stamp changes)."""
        size = self.cell.config.image_size
        key = (cam.name, size)
        if key not in self._infos:
            self._infos[key] = cdr.camera_info(0, 0, f"{cam.name}_optical", size, size, cam.intrinsics(size))
        return self._infos[key]

    def _image_prefix(self, cam, img: np.ndarray) -> tuple[bytes, bytes]:
        h, w, _ = img.shape
        key = (cam.name, h, w)
        if key not in self._image_prefixes:
            self._image_prefixes[key] = cdr.image_prefix(f"{cam.name}_optical", h, w, "rgb8", w * 3)
        return self._image_prefixes[key]

    def _publish_goal(self) -> None:
        if self.params["publish_images"] == "never":
            return  # rendering the goal costs two camera renders per reset, for nobody
        stamp = self.stamp()
        for name, img in self.cell.goal_images().items():
            self.pub_goal[name].publish(convert.image_msg(img, stamp, f"{name}_optical"))

    def _publish_model(self) -> None:
        """The robot's URDF on robot_description and the cameras on tf_static, at the first reset and when
        ``render_mesh`` (which alone changes the robot's meshes) changed."""
        if not self.params["publish_tf"] or self._model_of == self.cell.config.render_mesh:
            return
        self._model_of = self.cell.config.render_mesh
        self.pub_description.publish(String(data=self.cell.robot_urdf()))
        cams = [optical_frame(cam) for cam in self.cell.cameras]
        self.pub_tf_static.publish(convert.tf_message(cams, self.stamp(), self.params["world_frame"]))

    def _publish_event(self, event: int, reason: str) -> None:
        c = self.cell
        msg = EpisodeEvent(event=event, episode_id=self.episode_id, seed=c.seed, world=c.config.world,
                           task=c.config.task, layout=c.config.layout, tower_height=c.config.tower_height,
                           steps=c.step_index, reason=reason, success=self._succeeded(event),
                           block_displacement=float(c.last.info.get("block_displacement", 0.0)) if c.last else 0.0)
        msg.header.stamp, msg.header.frame_id = self.stamp(), self.params["world_frame"]
        self.pub_events.publish(msg)

    def _succeeded(self, event: int) -> bool:
        last = self.cell.last
        if event == EpisodeEvent.EVENT_STARTED or last is None:
            return False
        return episode_success(last.status, last.info.get("at_goal"))

    def state_values(self) -> StateValues:
        """This step's CellState fields as plain values and arrays (one source for both encodings)."""
        c, last = self.cell, self.cell.last
        v = StateValues(frame_id=self.params["world_frame"], step=c.step_index, episode_id=self.episode_id, seed=c.seed,
                        world=c.config.world, task=c.config.task, layout=c.config.layout,
                        tower_height=c.config.tower_height, goal=np.asarray(c.goal_position(), dtype=float),
                        joint_positions=c.joint_state()[1], status=contract.STATUS[last.status], status_reason=last.reason,
                        reward=float(last.reward), rejected_commands=self.rejected)
        if c.world == "kuka":
            grip, quat, yaw = c.gripper_pose()
            v.gripper_pose, v.gripper_yaw = np.concatenate([grip, quat]), float(yaw)
            bpos, bquat = c.block_poses()
            v.block_poses = np.hstack([bpos, bquat]) if len(bpos) else np.zeros((0, 7))
            v.goal_block, v.grasped = int(c.goal_block), bool(last.info.get("grasped", False))
            v.block_displacement = float(last.info.get("block_displacement", 0.0))
        else:
            v.gripper_pose = np.array([*convert_tip(c), 0.01, 0.0, 0.0, 0.0, 1.0])
        return v

    def cell_state(self) -> CellState:
        """This step's CellState message (for the step service; the topic gets ``cdr.cell_state``)."""
        v = self.state_values()
        msg = CellState(step=v.step, episode_id=v.episode_id, seed=v.seed, world=v.world, task=v.task,
                        layout=v.layout, tower_height=v.tower_height, status=v.status, status_reason=v.status_reason,
                        reward=v.reward, rejected_commands=v.rejected_commands, gripper_yaw=v.gripper_yaw,
                        goal_block=v.goal_block, grasped=v.grasped, block_displacement=v.block_displacement)
        msg.header.stamp, msg.header.frame_id = self.stamp(), v.frame_id
        msg.goal = convert.point(v.goal)
        msg.joint_positions = convert.float64s(v.joint_positions)
        msg.gripper_pose = convert.pose(v.gripper_pose[:3], v.gripper_pose[3:])
        msg.block_poses = [convert.pose(p[:3], p[3:]) for p in v.block_poses]
        return msg

    def feature_values(self) -> tuple[str, np.ndarray]:
        """(space name, feature vector) of this step."""
        c = self.cell
        space = c.config.observation_space
        if c.world == "reacher":
            return "none", c.features(None)
        if space == "images":
            return "sens", c.features("sens")
        return space, c.features(None)

    def features_msg(self) -> Features:
        """This step's Features message (for the step service; the topic gets ``cdr.features``)."""
        space, data = self.feature_values()
        msg = Features(step=self.cell.step_index, episode_id=self.episode_id, space=space)
        msg.header.stamp, msg.header.frame_id = self.stamp(), self.params["world_frame"]
        msg.data = convert.float32s(data)
        return msg

    def _publish_step(self) -> None:
        """One step's messages, in the order lockstep clients wait for them: ``features`` and ``cell_state``
        (a feature-based agent's observation, before any rendering), then each camera image as soon as it is
        rendered (an image client's observation; perception decodes one camera while the node renders the
        other), then what no lockstep client waits for: ``camera_info``, ``clock`` and ``joint_states``, which
        go out while the client computes its next command. Clients match messages by stamp or step, not by
        arrival order (docs/interfaces.md). The messages go out already serialized (cell_base.cdr): no Python
        message objects on this path."""
        stamp = self.stamp()
        sec, nsec, frame = stamp.sec, stamp.nanosec, self.params["world_frame"]
        c = self.cell
        space, data = self.feature_values()
        self.pub_features.publish(cdr.features(sec, nsec, frame, c.step_index, self.episode_id, space, data))
        self.pub_state.publish(cdr.cell_state(sec, nsec, self.state_values()))
        if self._images_wanted():
            self._publish_images(sec, nsec)
            for cam in c.cameras:
                self.pub_info[cam.name].publish(cdr.with_stamp(self._camera_info(cam), sec, nsec))
        self.pub_clock.publish(cdr.clock(sec, nsec))
        self._publish_joints()
        if self.params["publish_tf"]:
            self._publish_tf(stamp, frame)

    def _publish_tf(self, stamp, frame: str) -> None:
        """This step's frames on ``tf`` (message objects: only while someone reads them); in the real profile the
        world's frames go to ``evaluation/tf`` instead."""
        c, truth = self.cell, self.pub_tf_truth
        if self.pub_tf.get_subscription_count() > 0:
            self.pub_tf.publish(convert.tf_message(c.robot_frames() if truth else c.frames(), stamp, frame))
        if truth is not None and truth.get_subscription_count() > 0:
            truth.publish(convert.tf_message(c.world_frames(), stamp, frame))

    def _publish_joints(self) -> None:
        stamp = self.stamp()
        names, pos, vel = self.cell.joint_state()
        self.pub_joints.publish(cdr.joint_state(stamp.sec, stamp.nanosec, "", names, pos, vel))

    def _publish_images(self, sec: int, nsec: int) -> None:
        c = self.cell
        for cam in c.cameras:
            img = c.image(cam.name)
            self.pub_images[cam.name].publish(cdr.image(sec, nsec, self._image_prefix(cam, img), memoryview(img).cast("B")))

    def _on_camera_matched(self, status) -> None:
        if status.current_count_change > 0:
            self._images_for_late_subscribers()

    def _images_for_late_subscribers(self) -> None:
        """Camera streams are volatile (sensor QoS) and a lockstep cell waits, frozen, for its command:
        a perception node that subscribes after a step was published would wait forever for images
        that only the next step brings. So when a camera gains a subscriber, publish the current step's
        images again, same stamp, at once and at ``RESEND_AFTER_S`` while the step lasts: this side
        matches first, and a best-effort image sent before the reader has matched this writer is lost
        (a receiver that already has them sees a duplicate stamp and ignores it)."""
        if self.params["publish_images"] == "never" or self.cell.step_index == 0 or not hasattr(self, "pub_info"):
            return
        now = time.monotonic()
        self._resend = ((self.episode_id, self.cell.step_index), [now + d for d in RESEND_AFTER_S])
        self._resend_images()
        if self._resend_timer is None:
            self._resend_timer = self.create_timer(RESEND_AFTER_S[0], self._resend_tick)

    def _resend_tick(self) -> None:
        step, due = self._resend
        if step != (self.episode_id, self.cell.step_index) or not due:
            self._resend = (None, [])
            self.destroy_timer(self._resend_timer)
            self._resend_timer = None
            return
        if time.monotonic() >= due[0]:
            due.pop(0)
            self._resend_images()

    def _resend_images(self) -> None:
        stamp = self.stamp()
        for cam in self.cell.cameras:
            self.pub_info[cam.name].publish(cdr.with_stamp(self._camera_info(cam), stamp.sec, stamp.nanosec))
        self._publish_images(stamp.sec, stamp.nanosec)

    @property
    def resending(self) -> bool:
        """Whether the current step's images are still being sent again to a new camera subscriber."""
        return self._resend_timer is not None

    @property
    def steps_taken(self) -> int:
        """Steps simulated since the node started, over all episodes."""
        return self._steps_taken

    # -- commands -------------------------------------------------------------------------------
    def _reject(self, why: str) -> None:
        self.rejected += 1
        self.last_rejection = why
        if isinstance(why, Expected):  # normal: see Expected
            return self.get_logger().debug(f"rejected command: {why}")
        self._burst += 1
        if self._burst == 1:
            self.get_logger().warning(f"rejected command: {why} (further rejections are counted until a command "
                                      "is accepted; see cell_state.rejected_commands)")

    def _accepted(self) -> None:
        if self._burst > 1:
            self.get_logger().info(f"{self._burst} commands were rejected in that burst")
        self._burst = 0

    def _check_header(self, msg, size_ok: bool, what: str) -> str | None:
        if not size_ok:
            return what
        frame = msg.header.frame_id
        if frame and frame != self.params["world_frame"]:
            return f"frame_id {clip_text(frame)!r} is not {self.params['world_frame']!r}"
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if msg.step and stamp != (0, 0) and stamp < self._episode_stamp:
            # stamped with an observation from before this episode began: its step number means another step here
            return Expected(f"it answers step {msg.step} of an earlier episode (stamped {stamp[0]}."
                            f"{stamp[1]:09d} s, before episode {self.episode_id} began)")
        if self.mode == "lockstep" and 0 < msg.step < self.cell.step_index:
            return Expected(f"step index {msg.step} was answered already (current observation is "
                            f"{self.cell.step_index})")
        if msg.step > self.cell.step_index:
            return f"future step index {msg.step} (current observation is {self.cell.step_index})"
        return None

    def _on_gripper_shift(self, msg: GripperShift) -> None:
        if self.cell.world != "kuka":
            return self._reject("gripper_shift sent to a Reacher world (use joint_shift)")
        why = self._check_header(msg, True, "")
        if why:
            return self._reject(why)
        self._command(np.array([msg.dx, msg.dy, msg.dz, msg.dyaw]), msg.step)

    def _on_joint_shift(self, msg: JointShift) -> None:
        if self.cell.world != "reacher":
            return self._reject("joint_shift sent to a Kuka world (use gripper_shift)")
        why = self._check_header(msg, len(msg.shifts) == 2, f"joint_shift needs 2 shifts, got {len(msg.shifts)}")
        if why:
            return self._reject(why)
        self._command(np.asarray(msg.shifts, dtype=np.float64), msg.step)

    def _on_twist(self, msg: TwistStamped) -> None:
        """A Cartesian velocity (MoveIt Servo's input): velocity x the step period (1 / rate_hz) is one step's
        shift; unnumbered, so in realtime it ages by its arrival."""
        if why := self._check_frame(msg.header.frame_id):
            return self._reject(why)
        v, w = msg.twist.linear, msg.twist.angular
        if abs(w.x) > 0 or abs(w.y) > 0:
            return self._reject(f"angular velocity about x or y ({w.x:g}, {w.y:g}): the gripper only turns about z")
        self._command(np.array([v.x, v.y, v.z, w.z]) / self.params["rate_hz"])

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        """A joint trajectory controller's command: the named joints go to the last point's positions in one
        step (the cell checks the names, the values and the limits)."""
        if why := self._check_frame(msg.header.frame_id):
            return self._reject(why)
        if not msg.points:
            return self._reject("a joint trajectory without points")
        self._command(JointTarget(tuple(msg.joint_names), tuple(msg.points[-1].positions)))

    def _check_frame(self, frame: str) -> str | None:
        if frame and frame != self.params["world_frame"]:
            return f"frame_id {clip_text(frame)!r} is not {self.params['world_frame']!r}"
        return None

    def _command(self, shift, step: int = 0) -> None:
        if self.mode == "realtime":
            if isinstance(shift, JointTarget):
                try:
                    self.cell.joint_targets(list(shift.names), shift.positions)
                except InvalidCommand as exc:
                    return self._reject(str(exc))
            elif not np.all(np.isfinite(shift)):
                return self._reject(f"non-finite shift {shift.tolist()}")
            if step and self._stale(step):
                return self._reject(f"stale command: it answers step {step}, {self.cell.step_index - step} steps ago "
                                    f"(command_timeout {self.params['command_timeout']:g} s at rate_hz "
                                    f"{self.params['rate_hz']:g})")
            self._accepted()
            self._latest = (shift, self.get_clock().now().nanoseconds * 1e-9, step)
            return
        self._apply(shift)

    def _stale(self, step: int) -> bool:
        """Realtime: whether a command answering observation ``step`` of this episode is older than
        ``command_timeout``, counted in steps at ``rate_hz`` (so a late delivery does not make it new)."""
        return (self.cell.step_index - step) / self.params["rate_hz"] > self.params["command_timeout"]

    def _apply(self, shift) -> tuple[bool, str]:
        """One step: a shift (np.ndarray) or joint positions (JointTarget)."""
        if self.cell.done:
            why = "the episode is over (auto_reset is false); call the reset service first"
            self._reject(why)
            return False, why
        try:
            if isinstance(shift, JointTarget):
                result = self.cell.step_joints(shift.names, shift.positions)
            else:
                result = self.cell.step(shift)
        except InvalidCommand as exc:
            self._reject(str(exc))
            return False, str(exc)
        self._steps_taken += 1
        self._accepted()
        self._publish_step()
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
            return self._publish_joints()
        now = self.get_clock().now().nanoseconds * 1e-9
        shift = np.zeros(self.cell.action_size)
        if self._latest is not None and (not self._stale(self._latest[2]) if self._latest[2]
                                         else now - self._latest[1] <= self.params["command_timeout"]):
            shift = self._latest[0]
            if self._holding:
                self.get_logger().info("commands resumed")
                self._holding = False
        elif not self._holding and (self._latest is not None
                                    or now - self._episode_t0 > self.params["command_timeout"]):
            # (an episode's first steps before its first command hold still too, but are no watchdog timeout)
            self.get_logger().warning(f"watchdog: no command for {self.params['command_timeout']} s; holding still")
            self._holding = True
        self._apply(shift)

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
        if self.cell.world == "kuka":
            msg, size_ok = request.gripper, True
            shift = np.array([msg.dx, msg.dy, msg.dz, msg.dyaw])
        else:
            msg, size_ok = request.joints, len(request.joints.shifts) == 2
            shift = np.asarray(msg.shifts, dtype=np.float64)
        why = self._check_header(msg, size_ok, f"expected 2 joint shifts, got {len(request.joints.shifts)}")
        if why:
            self._reject(why)
            response.success, response.message = False, why
            response.state, response.features = self.cell_state(), self.features_msg()
            return response
        response.success, response.message = self._apply(shift)
        if self._terminal is not None:
            response.state, response.features, status = self._terminal
            self._terminal = None
            response.message = (f"the episode ended ({status}); auto_reset started episode {self.episode_id}, "
                                "now at step 1")
        else:
            response.state, response.features = self.cell_state(), self.features_msg()
        return response

    def destroy_node(self):
        self.cell.close()
        return super().destroy_node()


def clip_text(text: str, limit: int = 64) -> str:
    """``text`` cut to ``limit`` characters for logs and replies (a client may send 100,000 of them)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def convert_tip(cell) -> np.ndarray:

    return fingertip(cell.q)


DESCRIPTION = __doc__.split("\n\n")[0]


def main(args=None, prog="sim_node") -> int:
    ros_args = parse_cli(args, prog, DESCRIPTION, SPECS)
    return run_node(SimNode, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())
