"""The interface contract's names and QoS profiles, in one place (docs/interfaces.md).

Every node, tool and test imports its topic names and profiles from here.
Names are relative, so namespaces (``-r __ns:=/cell1``) and remaps work.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
"""Commands, clock, joint states, latents and rewards: reliable, volatile, depth 10."""
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Goal images and the observation topics (``features``, ``cell_state``): reliable, transient-local,
depth 1, so a subscriber that joins late (an agent started after the simulator) gets the current step."""
COMMANDS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
"""What a cell's command *subscriptions* use: reliable, KEEP_ALL, so bursts are queued, never overwritten
(publishers keep the reliable depth-10 profile; the two are compatible)."""
EVENTS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``episode_events``: reliable, transient-local, depth 10."""
SENSOR = qos_profile_sensor_data
"""Camera images and camera info: best effort, volatile, depth 5."""

FEATURES = "features"
CELL_STATE = "cell_state"
EPISODE_EVENTS = "episode_events"
GRIPPER_SHIFT = "gripper_shift"
JOINT_SHIFT = "joint_shift"
JOINT_STATES = "joint_states"
CLOCK = "clock"
LATENT = "latent"
REWARD = "reward"
RESET_SERVICE = "reset"
STEP_SERVICE = "step"
