"""sim_node's publishers: the step's messages, already serialized, the goal images, the robot model, the
episode events, and the current step's images again for a camera subscriber that joined late."""
from __future__ import annotations

import time

import numpy as np
from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from cell_base import cdr, convert
from cell_base.ros import contract
from cell_base.ros.contract import EVENTS, LATCHED, RELIABLE
from kuka_sim.frames import optical_frame

_NO_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
# lockstep: after a new camera subscriber, the current step's images go out again this long (s) after the first
# time, while the step lasts (the subscriber's side may match this writer later than this side matched it)
RESEND_AFTER_S = (0.1, 0.3, 1.0, 3.0)


class StepPublisher:
    """Every topic sim_node publishes. ``node`` is the SimNode: its cell, parameters, stamp and episode."""

    def __init__(self, node):
        self.node, self.params = node, node.params
        self._infos = {}  # (camera, image size) -> serialized CameraInfo, built once
        self._image_prefixes = {}  # (camera, height, width) -> cdr.image_prefix
        self._resend = (None, [])  # ((episode, step) whose images go out again, when: monotonic times)
        self._resend_timer = None
        self._model_of = None  # the render_mesh whose URDF robot_description holds
        self._make_publishers()

    def _publisher(self, msg_type, topic: str, qos: QoSProfile):
        # No QoS-event handlers on the publishers: rclpy's default ones (two per publisher) are
        # waitables that every executor iteration walks, which costs ~85 us of each lockstep step.
        # A subscriber with incompatible QoS or type is still reported, by the subscriber's own
        # default handlers; the command subscriptions keep theirs.
        return self.node.create_publisher(msg_type, topic, qos, event_callbacks=_NO_EVENTS)

    def _make_publishers(self) -> None:
        pub, node = self._publisher, self.node
        self.joints = pub(convert.JointState, contract.JOINT_STATES, RELIABLE)
        self.clock = pub(Clock, contract.CLOCK, RELIABLE)
        # latched: an agent that subscribes after the simulator still gets the current step
        real = self.params["profile"] == "real"
        truth = contract.evaluation_topic if real else str
        self.state = pub(CellState, truth(contract.CELL_STATE), LATCHED)
        self.features = pub(Features, truth(contract.FEATURES), LATCHED)
        self.events = pub(EpisodeEvent, truth(contract.EPISODE_EVENTS), EVENTS)
        self.images, self.info, self.goal = {}, {}, {}
        for cam in node.cell.cameras:
            # lockstep: a camera subscriber that joins between steps gets the current step's images (one
            # "matched" event handler per camera; measured: a 0.2 s polling timer cost 8% of lockstep speed)
            events = (PublisherEventCallbacks(matched=self._on_camera_matched, use_default_callbacks=False)
                      if node.mode == "lockstep" else _NO_EVENTS)
            self.images[cam.name] = node.create_publisher(convert.Image, contract.camera_topic(cam.name),
                                                          contract.SENSOR, event_callbacks=events)
            self.info[cam.name] = pub(convert.CameraInfo, contract.camera_info_topic(cam.name), contract.SENSOR)
            self.goal[cam.name] = pub(convert.Image, contract.goal_image_topic(cam.name), LATCHED)
        self.tf = self.tf_truth = None
        if self.params["publish_tf"]:
            self.tf = pub(TFMessage, contract.TF, contract.TF_QOS)
            # real profile: tf holds the arm's links only; the world's frames (goal, blocks) are ground truth
            self.tf_truth = pub(TFMessage, truth(contract.TF), contract.TF_QOS) if real else None
            self.tf_static = pub(TFMessage, contract.TF_STATIC, LATCHED)
            self.description = pub(String, contract.ROBOT_DESCRIPTION, LATCHED)

    # -- once per episode ---------------------------------------------------------------------
    def goal_images(self) -> None:
        if self.params["publish_images"] == "never":
            return  # rendering the goal costs two camera renders per reset, for nobody
        stamp = self.node.stamp()
        for name, img in self.node.cell.goal_images().items():
            self.goal[name].publish(convert.image_msg(img, stamp, f"{name}_optical"))

    def model(self) -> None:
        """The robot's URDF on robot_description and the cameras on tf_static, at the first reset and when
        ``render_mesh`` (which alone changes the robot's meshes) changed."""
        cell = self.node.cell
        if not self.params["publish_tf"] or self._model_of == cell.config.render_mesh:
            return
        self._model_of = cell.config.render_mesh
        self.description.publish(String(data=cell.robot_urdf()))
        cams = [optical_frame(cam) for cam in cell.cameras]
        self.tf_static.publish(convert.tf_message(cams, self.node.stamp(), self.params["world_frame"]))

    def event(self, msg: EpisodeEvent) -> None:
        msg.header.stamp, msg.header.frame_id = self.node.stamp(), self.params["world_frame"]
        self.events.publish(msg)

    # -- every step ----------------------------------------------------------------------------
    def step(self) -> None:
        """One step's messages, in the order lockstep clients wait for them: ``features`` and ``cell_state``
        (a feature-based agent's observation, before any rendering), then each camera image as soon as it is
        rendered (an image client's observation; perception decodes one camera while the node renders the
        other), then what no lockstep client waits for: ``camera_info``, ``clock`` and ``joint_states``, which
        go out while the client computes its next command. Clients match messages by stamp or step, not by
        arrival order (docs/interfaces.md). The messages go out already serialized (cell_base.cdr): no Python
        message objects on this path."""
        node = self.node
        stamp = node.stamp()
        sec, nsec, frame = stamp.sec, stamp.nanosec, self.params["world_frame"]
        space, data = node.feature_values()
        self.features.publish(cdr.features(sec, nsec, frame, node.cell.step_index, node.episode_id, space, data))
        self.state.publish(cdr.cell_state(sec, nsec, node.state_values()))
        if self._images_wanted():
            self._images(sec, nsec)
            self._camera_infos(sec, nsec)
        self.clock.publish(cdr.clock(sec, nsec))
        self.joint_states()
        if self.tf is not None:
            self._tf(stamp, frame)

    def joint_states(self) -> None:
        stamp = self.node.stamp()
        names, pos, vel = self.node.cell.joint_state()
        self.joints.publish(cdr.joint_state(stamp.sec, stamp.nanosec, "", names, pos, vel))

    def _images_wanted(self) -> bool:
        mode = self.params["publish_images"]
        if mode != "auto":
            return mode == "always"
        return any(pub.get_subscription_count() > 0 for pub in self.images.values())

    def _tf(self, stamp, frame: str) -> None:
        """This step's frames on ``tf`` (message objects: only while someone reads them); in the real profile the
        world's frames go to ``evaluation/tf`` instead."""
        c, truth = self.node.cell, self.tf_truth
        if self.tf.get_subscription_count() > 0:
            self.tf.publish(convert.tf_message(c.robot_frames() if truth else c.frames(), stamp, frame))
        if truth is not None and truth.get_subscription_count() > 0:
            truth.publish(convert.tf_message(c.world_frames(), stamp, frame))

    def camera_info(self, cam) -> bytes:
        """The camera's serialized CameraInfo, built once per camera and image size (only the stamp changes)."""
        size = self.node.cell.config.image_size
        key = (cam.name, size)
        if key not in self._infos:
            self._infos[key] = cdr.camera_info(0, 0, f"{cam.name}_optical", size, size, cam.intrinsics(size))
        return self._infos[key]

    def _camera_infos(self, sec: int, nsec: int) -> None:
        for cam in self.node.cell.cameras:
            self.info[cam.name].publish(cdr.with_stamp(self.camera_info(cam), sec, nsec))

    def image_prefix(self, cam, img: np.ndarray) -> tuple[bytes, bytes]:
        h, w, _ = img.shape
        key = (cam.name, h, w)
        if key not in self._image_prefixes:
            self._image_prefixes[key] = cdr.image_prefix(f"{cam.name}_optical", h, w, "rgb8", w * 3)
        return self._image_prefixes[key]

    def _images(self, sec: int, nsec: int) -> None:
        c = self.node.cell
        for cam in c.cameras:
            img = c.image(cam.name)
            self.images[cam.name].publish(cdr.image(sec, nsec, self.image_prefix(cam, img), memoryview(img).cast("B")))

    # -- late camera subscribers ----------------------------------------------------------------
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
        if self.params["publish_images"] == "never" or self.node.cell.step_index == 0 or not self.info:
            return
        now = time.monotonic()
        self._resend = (self._current_step(), [now + d for d in RESEND_AFTER_S])
        self._resend_images()
        if self._resend_timer is None:
            self._resend_timer = self.node.create_timer(RESEND_AFTER_S[0], self._resend_tick)

    def _current_step(self) -> tuple[int, int]:
        return self.node.episode_id, self.node.cell.step_index

    def _resend_tick(self) -> None:
        step, due = self._resend
        if step != self._current_step() or not due:
            self._resend = (None, [])
            self.node.destroy_timer(self._resend_timer)
            self._resend_timer = None
            return
        if time.monotonic() >= due[0]:
            due.pop(0)
            self._resend_images()

    def _resend_images(self) -> None:
        stamp = self.node.stamp()
        self._camera_infos(stamp.sec, stamp.nanosec)
        self._images(stamp.sec, stamp.nanosec)

    @property
    def resending(self) -> bool:
        """Whether the current step's images are still being sent again to a new camera subscriber."""
        return self._resend_timer is not None
