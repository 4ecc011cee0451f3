"""The interface contract's names and QoS profiles, in one place (docs/interfaces.md).

Every node, tool and test imports its topic names and QoS profiles from here (``test/cell_base/test_contract.py`` fails
on a topic literal or a profile built anywhere else). Names are relative, so namespaces (``-r __ns:=/cell1``) and
remaps work.
"""
from __future__ import annotations

from kuka_cell_msgs.msg import CellState
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
"""Commands, clock, joint states, latents and rewards: reliable, volatile, depth 10."""
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Goal images and the observation topics (``features``, ``cell_state``): reliable, transient-local,
depth 1, so a subscriber that joins late (an agent started after the simulator) gets the current step."""
COMMANDS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
"""What a cell's command *subscriptions* use: reliable, KEEP_ALL, so bursts are queued, never overwritten
(publishers keep the reliable depth-10 profile; the two are compatible)."""
LATCHED_QUEUE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""What a *subscriber* of a latched topic uses when it must see every step, not only the latest (a client
that trains or watches in lockstep): transient-local, so the sample published before this reader was
matched on the writer's side still comes (a volatile reader loses it, and with it a whole episode's
rewards: seen in ``kuka-cell demo``), and a queue of 10 (a terminal step and the next reset's step 1)."""
EVENTS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``episode_events``: reliable, transient-local, depth 10."""
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
"""``tf``: reliable, volatile, depth 100 (tf2_ros's broadcaster profile)."""
TF_LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
"""What a *subscriber* of ``tf`` uses that draws only the newest poses (the view): a queue of one, so poses it
had no time for are replaced by newer ones instead of waiting (bench/view_lag.py: at depth 100 a free-running
cell's tf waited about a second in the view's queue)."""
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
GOAL_LATENT = "goal_latent"
REWARD = "reward"
TF = "tf"
TF_STATIC = "tf_static"
ROBOT_DESCRIPTION = "robot_description"
RESET_SERVICE = "reset"
STEP_SERVICE = "step"

# A real arm's standard command interfaces (the arm bridge publishes them, sim_node also takes them): MoveIt
# Servo's Cartesian velocity input and a ros2_control joint trajectory controller's command topic, each under its
# controller's default node name (remap them to the arm's: ``-r servo_node/delta_twist_cmds:=...``).
TWIST_COMMAND = "servo_node/delta_twist_cmds"
JOINT_TRAJECTORY = "joint_trajectory_controller/joint_trajectory"
EMERGENCY_STOP = "emergency_stop"
"""``std_msgs/Bool``, latched: true stops the arm bridge (zero motion) until a false releases it."""
START_EPISODE = "start_episode"
"""``std_srvs/Trigger`` of agent_node in the real-cell profile: start an episode now (also: a new goal)."""
EVALUATION = "evaluation"
"""The namespace of the ground truth in the real-cell profile (``evaluation/cell_state``, ...): what a real cell
lacks, published for an evaluator only."""
GROUND_TRUTH = (CELL_STATE, FEATURES, EPISODE_EVENTS)
"""The simulator's ground truth: in the real-cell profile it moves under ``evaluation/``."""


def evaluation_topic(topic: str) -> str:
    """Where a ground-truth topic goes in the real-cell profile."""
    return f"{EVALUATION}/{topic}"


# Kuka has the cameras camera_xz and camera_yz, Reacher one camera named camera.
KUKA_CAMERAS = ("camera_xz", "camera_yz")
REACHER_CAMERAS = ("camera",)
CAMERAS = {"kuka": KUKA_CAMERAS, "reacher": REACHER_CAMERAS}
"""The cameras of each world, in the order their images stack into an observation."""
COMMAND = {"kuka": GRIPPER_SHIFT, "reacher": JOINT_SHIFT}
"""The command topic of each world."""

STATUS = {"running": CellState.STATUS_RUNNING, "success": CellState.STATUS_SUCCESS,
          "failure": CellState.STATUS_FAILURE, "truncated": CellState.STATUS_TRUNCATED}
"""``cell_state.status`` by name (kuka_cell_msgs/CellState's constants)."""
STATUS_NAMES = {v: k for k, v in STATUS.items()}


def camera_topic(camera: str) -> str:
    """A camera's image topic (``sensor_msgs/Image``, sensor QoS)."""
    return f"{camera}/image_raw"


def camera_info_topic(camera: str) -> str:
    """A camera's intrinsics topic (``sensor_msgs/CameraInfo``, sensor QoS)."""
    return f"{camera}/camera_info"


def goal_image_topic(camera: str) -> str:
    """A camera's view of the goal (``sensor_msgs/Image``, latched): the goal image of the reach tasks."""
    return f"goal/{camera}/image_raw"


def sensor(depth: int) -> QoSProfile:
    """The sensor profile (best effort, volatile) with a queue of ``depth``: a reader that must not lose images
    while it is busy (perception_node's ``image_depth``)."""
    return QoSProfile(depth=depth, reliability=SENSOR.reliability, durability=SENSOR.durability, history=SENSOR.history)


def profile(reliable: bool, latched: bool, depth: int = 10, keep_all: bool = False) -> QoSProfile:
    """A profile by its parts, for the bag tools, which record and replay whatever QoS a topic was offered with."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


# Every topic of the contract: relative name -> (message type, QoS profile name as docs/interfaces.md names it).
PROFILES = {"reliable": RELIABLE, "latched": LATCHED, "events": EVENTS, "sensor": SENSOR, "tf": TF_QOS}
TOPICS: dict[str, tuple[str, str]] = {
    JOINT_STATES: ("sensor_msgs/JointState", "reliable"),
    **{camera_topic(c): ("sensor_msgs/Image", "sensor") for c in KUKA_CAMERAS + REACHER_CAMERAS},
    **{camera_info_topic(c): ("sensor_msgs/CameraInfo", "sensor") for c in KUKA_CAMERAS + REACHER_CAMERAS},
    **{goal_image_topic(c): ("sensor_msgs/Image", "latched") for c in KUKA_CAMERAS + REACHER_CAMERAS},
    CLOCK: ("rosgraph_msgs/Clock", "reliable"),
    CELL_STATE: ("kuka_cell_msgs/CellState", "latched"),
    FEATURES: ("kuka_cell_msgs/Features", "latched"),
    EPISODE_EVENTS: ("kuka_cell_msgs/EpisodeEvent", "events"),
    GRIPPER_SHIFT: ("kuka_cell_msgs/GripperShift", "reliable"),
    JOINT_SHIFT: ("kuka_cell_msgs/JointShift", "reliable"),
    LATENT: ("kuka_cell_msgs/LatentState", "latched"),
    GOAL_LATENT: ("kuka_cell_msgs/LatentState", "latched"),
    REWARD: ("kuka_cell_msgs/Reward", "latched"),
    TF: ("tf2_msgs/TFMessage", "tf"),
    TF_STATIC: ("tf2_msgs/TFMessage", "latched"),
    ROBOT_DESCRIPTION: ("std_msgs/String", "latched"),
    TWIST_COMMAND: ("geometry_msgs/TwistStamped", "reliable"),
    JOINT_TRAJECTORY: ("trajectory_msgs/JointTrajectory", "reliable"),
    EMERGENCY_STOP: ("std_msgs/Bool", "latched"),
}
_EVALUATED = (*GROUND_TRUTH, TF)
EVALUATION_TOPICS = tuple(evaluation_topic(t) for t in _EVALUATED)
"""What the real-cell profile publishes for an evaluator only: the ground truth, and on ``evaluation/tf`` the world's
frames (goal, blocks), while ``tf`` keeps the arm's links."""
TOPICS |= {evaluation_topic(t): TOPICS[t] for t in _EVALUATED}
SERVICES = {RESET_SERVICE: "kuka_cell_msgs/srv/ResetCell", STEP_SERVICE: "kuka_cell_msgs/srv/StepCell",
            START_EPISODE: "std_srvs/srv/Trigger"}
