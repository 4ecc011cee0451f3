"""agent_node: a trained policy drives the cell over topics (features or latent -> gripper_shift / joint_shift).

Thin node: messages <-> numpy; the decisions and every safety rule live in
``rl_agent.core`` (no rclpy). Subscribes ``features`` (or, for a policy trained on
VAE latents, ``latent`` from perception_node, matched to ``cell_state`` by stamp; a latent
of another VAE than the policy's, by ``model_id``, is never acted on) and ``cell_state``
(latched, so it may start before or after the simulator), ``episode_events`` (one log line
per finished episode: result, steps, displacement); publishes ``gripper_shift`` (Kuka) or
``joint_shift`` (Reacher, a 2-action policy). It answers each running step once, with that
step, as soon as the step's observation and ``cell_state`` are both here, in whichever order
they came, and never a step older than one it answered; in realtime mode (the cell does not
wait) not an observation older than ``obs_timeout`` either.
With an empty ``policy`` it loads the bundled policy for the task and feature space it
sees (``rl_agent/models``, each with its card); with ``input:=latent``, the bundled
visual-loop policy of the world it sees.
Kuka: before its first command it checks the sim's ``grasp_point`` against the policy's
(``rl_agent.ros.cell_check``).
"""
from __future__ import annotations

import time
from collections import OrderedDict, deque
from dataclasses import dataclass

import numpy as np
from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features, GripperShift, JointShift, LatentState
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from cell_base.devices import device_problem
from cell_base.params import ParamSpec, busy_wait_spec, spin_spec
from cell_base.ros.contract import (
    CELL_STATE,
    EPISODE_EVENTS,
    EVENTS,
    FEATURES,
    GOAL_LATENT,
    GRIPPER_SHIFT,
    JOINT_SHIFT,
    JOINT_STATES,
    LATCHED,
    LATCHED_QUEUE,
    LATENT,
    RELIABLE,
    START_EPISODE,
)
from cell_base.ros.node import NodeExit, declare, parse_cli, run_node
from kuka_sim.config import WORLD_RULES
from kuka_sim.ros.sim_world import gripper_command, joint_command
from rl_agent.bundled_models import bundled_policy
from rl_agent.core import AgentCore
from rl_agent.policy import Policy, PolicyError
from rl_agent.real_cell import RealEpisodes, Step
from rl_agent.ros.cell_check import GraspPointCheck
from rl_agent.ros.goal_latent import GoalLatent

SPECS = [
    ParamSpec("policy", "", "policy run directory or model.zip; empty: the bundled policy for the task and "
              "feature space seen on the topics"),
    ParamSpec("input", "features", "with an empty policy: which observation drives the bundled policy, features "
              "(Chapter 3) or latent (the visual loop; needs perception_node); a given policy decides by its card",
              choices=("features", "latent"), read_only=True),
    ParamSpec("cell", "sim", "sim: the simulator's whole contract (episodes from cell_state); real: only what a "
              "real cell has (latent, goal_latent, joint_states): the agent keeps its own episodes (a new goal or "
              "start_episode starts one; goal_distance or max_steps ends it) and acts in realtime "
              "(docs/interfaces.md, \"The real-cell profile\")", choices=("sim", "real"), read_only=True),
    ParamSpec("world", "kuka", "cell:=real with an empty policy: whose bundled visual-loop policy to run",
              choices=("kuka", "reacher"), read_only=True),
    ParamSpec("max_steps", 0, "cell:=real: observations per episode, of which all but the last are answered (0: "
              "the policy's own, from its card)", min=0, max=10_000_000),
    ParamSpec("goal_distance", 0.0, "cell:=real: an episode ends once the latent distance ||z - z_goal|| is under "
              "this (0: only the step limit ends it)", min=0.0, max=1e6),
    ParamSpec("mode", "lockstep", "lockstep (the cell waits for each answer) or realtime (it does not: an "
              "observation older than obs_timeout is not answered); both answer each step once",
              choices=("lockstep", "realtime"), read_only=True),
    ParamSpec("rate_hz", 10.0, "realtime mode: how often per second an observation that could not be answered on "
              "arrival (no command subscriber yet, the cell check under way) is tried again", min=0.1, max=1000.0,
              read_only=True),
    ParamSpec("obs_timeout", 2.0, "realtime mode: an observation older than this (s, since it arrived) is not "
              "acted on", min=0.001, max=3600.0),
    ParamSpec("max_shift_xyz", 0.1, "clamp of each of dx, dy, dz (m)", min=1e-6, max=10.0),
    ParamSpec("max_shift_yaw", 0.5, "clamp of dyaw (rad)", min=1e-6, max=10.0),
    ParamSpec("deterministic", True, "act with the policy's mean action (false: sample)"),
    ParamSpec("world_frame", "world", "header.frame_id of the published commands"),
    ParamSpec("device", "cpu", "torch device of the policy", choices=("cpu", "cuda", "auto")),
    spin_spec("observations and cell_state (timers as before)"),
    busy_wait_spec("the next observation"),
    ParamSpec("cell_check_timeout", 3.0, "Kuka: how long (s) to wait for the cell_state publisher's get_parameters "
              "service before acting without knowing its grasp_point", min=0.0, max=3600.0, read_only=True),
]
KEEP_STATES = 64
"""How many recent cell_states are kept to match observations that arrive after the next step's cell_state."""
KEEP_OBSERVATIONS = 8
"""How many observations wait for their cell_state at most (the oldest goes first)."""


@dataclass
class Observation:
    """One features or latent message, as the node keeps it until its step is answered."""

    data: np.ndarray
    episode_id: int | None  # None for a latent: it belongs to the cell_state of its stamp
    step: int
    space: str
    header_stamp: object  # the message's builtin_interfaces/Time, for the command's header
    stamp: tuple[int, int]
    received: float
    model_id: str = ""


EVENT_NAMES = {EpisodeEvent.EVENT_STARTED: "started", EpisodeEvent.EVENT_SUCCEEDED: "success",
               EpisodeEvent.EVENT_FAILED: "failure", EpisodeEvent.EVENT_TRUNCATED: "truncated"}


class AgentNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__("agent_node", **kwargs)
        self.params = declare(self, SPECS)
        self.fast_spin = self.params["spin"] == "fast"  # cell_base.ros.node.spin reads it
        self.busy_wait = self.params["busy_wait_us"] * 1e-6  # (and this)
        import torch

        torch.set_num_threads(1)  # a small MLP per step: more threads only contend with the sim and perception

        if problem := device_problem(self.params["device"]):  # at start-up, also when the policy is chosen later
            raise ValueError(problem)
        self.core: AgentCore | None = None
        self.input = self.params["input"]
        if self.params["policy"]:
            self.core = self._make_core(self.params["policy"])  # a missing/damaged policy fails start-up
            self.input = "latent" if self.core.policy.card.get("config", {}).get("obs") == "latent" else "features"
        self.task, self.world = "", ""
        self.states: deque = deque(maxlen=KEEP_STATES)  # (stamp, episode_id, step, status) of recent cell_states
        self.pending: OrderedDict[tuple, Observation] = OrderedDict()  # observations not decided yet, by arrival
        self.episodes = {"success": 0, "failure": 0, "truncated": 0}  # ended episodes by their sim_node event
        self.succeeded = 0  # ended episodes the task judged successful (EpisodeEvent.success)
        self._burst = 0
        self._checked: tuple | None = None  # the (space, size) the policy was checked against
        self.cell_check: GraspPointCheck | None = None  # the grasp_point question to the sim, once asked
        # lockstep: a simulator whose command subscription matches after the answer to its step went out (a restarted
        # one, whose first cell_state beat the match) gets that answer again (see _on_command_matched)
        events = PublisherEventCallbacks(matched=self._on_command_matched, use_default_callbacks=False)
        self.pub = self.create_publisher(GripperShift, GRIPPER_SHIFT, RELIABLE, event_callbacks=events)
        self.pub_joint = self.create_publisher(JointShift, JOINT_SHIFT, RELIABLE, event_callbacks=events)
        self._last_command = None  # (newest (stamp, episode, step) when it went out, message, publisher)
        cfg = self.core.policy.card.get("config", {}) if self.core is not None else {}
        self.goal_conditioned = bool(cfg.get("goal_conditioned", False))
        self.goal = GoalLatent(cfg.get("goal_input", "stack"), self.get_logger(), self.resolve_topic_name(GOAL_LATENT))
        self.episode_start: tuple | None = None  # stamp of the current episode's first cell_state
        self.real = self.params["cell"] == "real"
        self.episodes_own: RealEpisodes | None = None
        self.joints_at: float | None = None  # when the arm's joint_states last came (cell:=real)
        if self.real:
            self._start_real_cell()
        else:
            self._start_sim_cell()
        # every message that may complete a step answers it at once; the timer tries again what could not be
        # answered then (no command subscriber yet: the sim has not matched our publisher; the cell check)
        realtime = self.params["mode"] == "realtime" or self.real
        self.create_timer(1.0 / self.params["rate_hz"] if realtime else 0.1, self._act)
        self.get_logger().info("waiting for observations on " +
                               self.resolve_topic_name(LATENT if self.input == "latent" else FEATURES))

    def _start_sim_cell(self) -> None:
        """cell:=sim: observations matched to the simulator's cell_state, episodes from its events."""
        # queued (LATCHED_QUEUE): two steps published while this node is busy must both arrive, or the first
        # could never be answered
        if self.input == "latent":
            self.create_subscription(LatentState, LATENT, self._on_latent, LATCHED_QUEUE)
            if self.goal_conditioned:  # the policy observes [z_t, z_goal]: the goal's latent, too
                self.create_subscription(LatentState, GOAL_LATENT, self._on_goal_latent, LATCHED)
        else:
            self.create_subscription(Features, FEATURES, self._on_features, LATCHED_QUEUE)
        # the simulator's ground truth: episodes and steps
        self.create_subscription(CellState, CELL_STATE, self._on_state, LATCHED_QUEUE)
        self.create_subscription(EpisodeEvent, EPISODE_EVENTS, self._on_event, EVENTS)

    # -- the real-cell profile ----------------------------------------------------------------
    def _start_real_cell(self) -> None:
        """cell:=real: the policy (a latent one), its episodes kept here, and only a real cell's topics."""
        if self.core is None:
            self.core = self._make_core(bundled_policy("reach", "latent", self.params["world"]))
        card = self.core.policy.card.get("config", {})
        if card.get("obs") != "latent":
            raise ValueError("cell:=real needs a policy trained on VAE latents: a real cell has no features")
        self.input, self.world, self.task = "latent", card.get("world", self.params["world"]), card.get("task", "")
        self.goal_conditioned, self.goal.goal_input = bool(card.get("goal_conditioned")), card.get("goal_input", "stack")
        self.episodes_own = RealEpisodes(self.params["max_steps"] or int(card.get("max_steps", 20)),
                                         self.params["goal_distance"])
        self.create_subscription(LatentState, LATENT, self._on_latent, LATCHED_QUEUE)
        self.create_subscription(LatentState, GOAL_LATENT, self._on_goal_latent, LATCHED)
        self.create_subscription(JointState, JOINT_STATES, self._on_joints, RELIABLE)
        self.create_service(Trigger, START_EPISODE, self._on_start)

    def _on_joints(self, msg: JointState) -> None:
        self.joints_at = time.monotonic()

    def _on_start(self, request, response):
        self.episodes_own.trigger()
        response.success, response.message = True, f"episode {self.episodes_own.episode + 1} starts with the next latent"
        self.get_logger().info(response.message)
        return response

    def _act_real(self) -> None:
        """Answer the waiting latents in order, each by this node's own episode (rl_agent.real_cell)."""
        out = self.pub_joint if self.core.policy.action_size == 2 else self.pub
        for key, obs in list(self.pending.items()):
            if out.get_subscription_count() == 0:
                return  # nobody listens yet: the timer tries again
            if self.joints_at is None or time.monotonic() - self.joints_at > self.params["obs_timeout"]:
                self._hold(f"no {self.resolve_topic_name(JOINT_STATES)} for {self.params['obs_timeout']:g} s: the "
                           "arm's driver is not running")
                return
            data = obs.data
            if self.goal_conditioned and (data := self._with_goal(obs)) is None:
                return
            del self.pending[key]
            self._answer_real(obs, data)

    def _answer_real(self, obs: Observation, data) -> None:
        ep = self.episodes_own
        before = (ep.episode, ep.ended)
        step = ep.judge(obs.stamp, obs.data, self.goal.z)
        if (ep.episode, ep.ended) != before and ep.ended and before[0] == ep.episode:
            self.get_logger().info(f"episode {ep.episode} (this agent's): {ep.ended}; waiting for a new goal or "
                                   f"{self.resolve_topic_name(START_EPISODE)}")
        if not isinstance(step, Step):
            return
        self._check_latent_vae(obs.model_id)
        decision = self.core.decide(data, step.episode, step.step, obs.received, time.monotonic(), lockstep=False,
                                    stamp=obs.stamp)
        if decision.hold:
            return self._hold(decision.reason)
        self._burst = 0
        self._publish(decision.shift, 0, obs.header_stamp)

    def _make_core(self, path) -> AgentCore:
        return load_core(path, self.params, self.get_logger())

    # -- callbacks ---------------------------------------------------------------------------
    def _on_state(self, msg: CellState) -> None:
        self.task, self.world = msg.task, msg.world
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self.states and stamp < self.states[-1][0]:
            # one simulator's clock never runs back: a restarted one (or a bag played again); the old run's states
            # would match this run's observations of the same stamps (docs/interfaces.md, "Restarts")
            self.states.clear()
        self.states.append((stamp, msg.episode_id, msg.step, msg.status))
        if msg.step == 1:
            self.episode_start = stamp
        self._act()

    def _on_event(self, msg: EpisodeEvent) -> None:
        name = EVENT_NAMES.get(msg.event, str(msg.event))
        if name == "started":
            return
        self.episodes[name] = self.episodes.get(name, 0) + 1
        self.succeeded += bool(msg.success)
        done = sum(self.episodes.values())
        judged = " (at the goal)" if msg.success and name == "truncated" else ""
        self.get_logger().info(f"episode {msg.episode_id}: {name}{judged} in {msg.steps} steps, block displacement "
                               f"{msg.block_displacement:.4f} m{' (' + msg.reason + ')' if msg.reason else ''}; "
                               f"success {self.succeeded}/{done}")

    def _on_features(self, msg: Features) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self._observe(Observation(np.asarray(msg.data, dtype=np.float64), msg.episode_id, msg.step, msg.space,
                                  msg.header.stamp, stamp, time.monotonic()), (msg.episode_id, msg.step))

    def _on_latent(self, msg: LatentState) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self._observe(Observation(np.asarray(msg.mean, dtype=np.float64), None, msg.step, "latent", msg.header.stamp,
                                  stamp, time.monotonic(), msg.model_id), stamp)

    def _observe(self, obs: Observation, key: tuple) -> None:
        self.pending[key] = obs  # a re-send of the same step replaces it
        while len(self.pending) > KEEP_OBSERVATIONS:
            self.pending.popitem(last=False)
        self._act()

    def _on_goal_latent(self, msg: LatentState) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self.goal.update(msg.mean, msg.model_id, stamp)
        if self.real:
            if self.episodes_own.new_goal(stamp):
                self.get_logger().info(f"new goal: episode {self.episodes_own.episode} (this agent's) starts")
            return
        self.get_logger().info("new goal latent: the policy aims at it from the next observation on")

    def _ensure_policy(self, space: str, size: int) -> bool:
        if self.core is None:
            if not self.task:
                return False  # the task comes with cell_state; wait for it
            path = bundled_policy(self.task, space, self.world)
            if path is None:
                raise NodeExit(f"no bundled policy for task '{self.task}' with '{space}' features; "
                               "pass one with -p policy:=RUN_DIR")
            self.core = self._make_core(path)
        if self._checked != (space, size):  # the first observation, or a topic that changed its space mid-run
            why = self.core.space_mismatch(space, size)
            if why:
                raise NodeExit(f"policy does not fit the observations: {why}")
            self._checked = (space, size)
        return True

    def _cell_checked(self) -> bool:
        """True once a Kuka sim's grasp_point is known to be the policy's, or cannot be known (see the module
        docstring); False while the question is out. Raises NodeExit on a mismatch."""
        rules = WORLD_RULES.get(self.world)
        if rules is None or not rules.grasp_point:
            return True
        if self.cell_check is None:
            self.cell_check = GraspPointCheck(self, self.core.policy.env_kwargs.get("grasp_point"),
                                               self.params["cell_check_timeout"])
        return self.cell_check.passed()

    def _state_of(self, obs: Observation) -> tuple | None:
        """(episode id, step, status) of the observation's cell_state, once that is here, else None. Features carry
        their episode and step; a latent is matched by stamp (its own step is 0 when perception encoded the images
        before that step's cell_state reached it: two topics, no order between them)."""
        for stamp, episode_id, step, status in reversed(self.states):
            if (stamp == obs.stamp) if obs.episode_id is None else ((episode_id, step) == (obs.episode_id, obs.step)):
                return episode_id, step, status
        return None

    def _with_goal(self, obs: Observation):
        """A goal-conditioned latent policy's input (rl_agent.ros.goal_latent); None (held) while waiting."""
        return self.goal.input_for(obs.data, obs.model_id, self.episode_start)

    def _check_latent_vae(self, model_id: str) -> None:
        want = self.core.policy.card.get("vae_model_id")
        if want and model_id != want:
            raise NodeExit(f"the latents come from VAE {model_id!r} but the policy was trained on VAE "
                           f"{want!r}; run perception_node with the policy's checkpoint")

    def _act(self) -> None:
        """Answer the waiting observations whose cell_state is here, oldest first; one that must wait (see
        :meth:`_answer`) keeps its place and those behind it, for the next try."""
        if self.real:
            return self._act_real()
        for key, obs in list(self.pending.items()):
            state = self._state_of(obs)
            if state is None:
                continue  # its cell_state is not here yet
            if state[0] != self.states[-1][1]:
                # of an episode that is over (a newer one started): not answered (realtime, its step number would
                # land on the new episode's steps), but kept while it is among the newest: matched by stamp, a
                # latent can meet a restarted simulator's observation before that simulator's first cell_state
                continue
            if not self._answer(obs, *state):
                return
            del self.pending[key]

    def _answer(self, obs: Observation, episode_id: int, step: int, status: int) -> bool:
        """Decide on one observation of a known step: True when it is done with (answered, held, or the episode's
        last observation, which has nothing to answer), False when it must wait and be tried again."""
        if status != CellState.STATUS_RUNNING:
            return True  # the episode's last observation has nothing to answer
        data = obs.data
        if obs.space == "latent" and self.goal_conditioned and (data := self._with_goal(obs)) is None:
            return False
        if not self._ensure_policy(obs.space, data.size) or not self._cell_checked():
            return False
        out = self.pub_joint if self.core.policy.action_size == 2 else self.pub
        if out.get_subscription_count() == 0:
            return False  # nobody listens yet (a command now would be lost): the timer tries again
        if obs.space == "latent":
            self._check_latent_vae(obs.model_id)
        decision = self.core.decide(data, episode_id, step, obs.received, time.monotonic(),
                                    lockstep=self.params["mode"] == "lockstep", stamp=obs.stamp)
        if decision.hold:
            self._hold(decision.reason)
            return True
        if self._burst > 1:
            self.get_logger().info(f"{self._burst} observations were held in that burst")
        self._burst = 0
        self._publish(decision.shift, step, obs.header_stamp)
        return True

    def _hold(self, reason: str) -> None:
        """Count a held observation; log the first of a burst (an observation already answered is no hold)."""
        if reason.startswith("already answered"):
            return
        self._burst += 1
        if self._burst == 1:
            self.get_logger().warning(f"holding (no command sent): {reason}; further holds are counted until a "
                                      "command is sent")

    def _publish(self, s, step: int, stamp) -> None:
        """The shift as the world's command: Reacher joint shifts, Kuka a gripper shift."""
        cmd, pub = (joint_command(step, s), self.pub_joint) if s.size == 2 else (gripper_command(step, s), self.pub)
        cmd.header.stamp, cmd.header.frame_id = stamp, self.params["world_frame"]
        pub.publish(cmd)
        self._last_command = (self._newest_state(), cmd, pub)

    def _newest_state(self) -> tuple | None:
        return tuple(self.states[-1][:3]) if self.states else None

    def _on_command_matched(self, status) -> None:
        """Lockstep: a new command subscriber while the newest cell_state is still the step last answered (the
        simulator has not moved on) gets that answer again: a reliable command sent before a subscriber matched
        this writer never reaches it, and a restarted simulator would wait for it forever. A simulator that already
        had it has moved on by then, or rejects the repeat as a stale step. Never on a real cell (``cell:=real``,
        which acts in realtime): a repeated command would move the arm twice."""
        last = self._last_command
        if (status.current_count_change > 0 and last is not None and self.params["mode"] == "lockstep"
                and not self.real and last[0] == self._newest_state()):
            last[2].publish(last[1])

def load_core(path, p: dict, logger) -> AgentCore:
    """The policy at ``path`` on the node's device, behind the safety rules of its parameters ``p``."""
    device = p["device"]
    if device == "auto":
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        policy = Policy(path, device=device)
    except PolicyError as exc:
        raise ValueError(str(exc)) from None
    logger.info(f"policy {path}: {policy.obs_size} features -> {policy.action_size} actions "
                f"({policy.env_kwargs.get('task', '?')}, {policy.env_kwargs.get('observation_space', '?')})")
    return AgentCore(policy, p["max_shift_xyz"], p["max_shift_yaw"], p["obs_timeout"], p["deterministic"])


DESCRIPTION = __doc__.split("\n\n")[0]


def main(args=None, prog="agent_node") -> int:
    ros_args = parse_cli(args, prog, DESCRIPTION, SPECS)
    return run_node(AgentNode, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())
