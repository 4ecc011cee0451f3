"""Training through the ROS graph: cells that speak the interface contract, as gymnasium / SB3 envs.

A *cell* is whatever serves the contract under a namespace (docs/interfaces.md): our
``sim_node`` today, a real arm's driver later, in any process or on any machine of the
same ROS domain. Each step publishes one ``gripper_shift`` (answering the current step)
and waits, by deadline, for that cell's ``features`` and ``cell_state`` of the next step;
a reset calls its ``reset`` service. So for the same seed and actions a graph episode gives
exactly the observations and rewards of the in-process ``CellEnv`` (tested).

- :class:`GraphEnv`: one cell as a ``gymnasium.Env``.
- :class:`GraphVecEnv`: N cells as an SB3 ``VecEnv``: commands go to every cell at once
  and the env waits for all answers, so N simulator processes step in parallel.
- :func:`launch_cells`: starts N ``sim_node`` processes in namespaces ``/cell1`` .. ``/cellN``
  (``kuka-cell train-agent --cells N``); ``--attach /a /b`` uses cells that already run.

The cells must run in lockstep with ``auto_reset:=false`` (the env resets them itself).

**Latents** (``latent=True``, the visual loop): the observation is the ``latent`` that a
``perception_node`` beside the cell publishes (matched to ``cell_state`` by stamp), the
state-similarity reward is that node's ``reward`` (or, ``hand-crafted``, ``cell_state``'s),
and Reacher cells get ``joint_shift``. ``launch_cells`` then starts one perception_node per
cell with the VAE checkpoint. The same policy trains in-process (rl_agent.visual) or here.
"""
from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import rclpy
from gymnasium import spaces
from kuka_cell_msgs.msg import CellState, Features, LatentState, Reward
from kuka_cell_msgs.srv import ResetCell
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.validate_namespace import validate_namespace

from cell_base import cdr
from cell_base.ros import contract
from cell_base.ros.fast_spin import SubscriptionWaiter
from cell_base.ros.node import ros_init
from kuka_sim.config import TASK_RULES, at_goal, episode_success
from kuka_sim.envs import DEFAULT_SCALE
from kuka_sim.ros.sim_world import SHIFT_TYPES, WORLDS
from rl_agent.envs import observation_size

STATUS_SUCCESS, STATUS_FAILURE, STATUS_TRUNCATED = (contract.STATUS[k] for k in ("success", "failure", "truncated"))


def namespace_problem(ns: str) -> str | None:
    """Why ``ns`` (with or without its leading slash) is no valid ROS namespace for a cell, or None."""
    try:
        validate_namespace(ns if ns.startswith("/") else "/" + ns)
    except InvalidNamespaceException as exc:
        return f"is not a valid ROS namespace: {str(exc).splitlines()[0]}"
    return None


class GraphError(RuntimeError):
    """A cell did not answer in time or refused a reset (the message names the cell)."""


class CellClient:
    """Topics and the reset service of one cell (namespace), on a shared client node."""

    def __init__(self, node, namespace: str, latent: bool = False, world: str = "kuka"):


        ns = namespace.rstrip("/")
        self.namespace = ns or "/"
        obs_qos = contract.LATCHED_QUEUE  # transient-local like the contract's writers, a queue of 10
        self.features: dict[tuple[int, int], np.ndarray] = {}
        self.states: dict[tuple[int, int], object] = {}
        self.latent, self.world = latent, world
        self.latents: dict[tuple[int, int], np.ndarray] = {}  # by stamp
        self.rewards: dict[tuple[int, int], float] = {}  # by stamp
        # raw: the callbacks read the bytes (cell_base.cdr) instead of rclpy building message objects
        def sub(msg_type, topic, callback):
            def guarded(data: bytes) -> None:
                try:
                    callback(data)
                except ValueError as exc:  # not what the contract says: counted and dropped, never acted on
                    self.malformed += 1
                    node.get_logger().warning(f"{ns}/{topic}: {exc}", throttle_duration_sec=5.0)

            return node.create_subscription(msg_type, f"{ns}/{topic}", guarded, obs_qos, raw=True)

        self.malformed = 0

        if latent:
            self.subscriptions = [sub(LatentState, contract.LATENT, self._on_latent),
                                  sub(Reward, contract.REWARD, self._on_reward)]
        else:
            self.subscriptions = [sub(Features, contract.FEATURES, self._on_features)]
        self.subscriptions.append(sub(CellState, contract.CELL_STATE, self._on_state))
        self.commands = WORLDS[world]
        topic = self.commands.shift_topic
        self.pub = node.create_publisher(SHIFT_TYPES[topic], f"{ns}/{topic}", contract.RELIABLE)
        self.reset_client = node.create_client(ResetCell, f"{ns}/{contract.RESET_SERVICE}")
        self.ResetCell = ResetCell
        self.episode_id = 0
        self.step = 0

    def _on_features(self, data: bytes) -> None:
        msg = cdr.read_features(data)
        self.features[(msg.episode_id, msg.step)] = msg.data
        if len(self.features) > 64:
            self.features.pop(next(iter(self.features)))

    def _on_state(self, data: bytes) -> None:
        msg = cdr.read_cell_state(data)
        self.states[(msg.episode_id, msg.step)] = msg
        if len(self.states) > 64:
            self.states.pop(next(iter(self.states)))

    def _on_latent(self, data: bytes) -> None:
        msg = cdr.read_latent_state(data)
        self.latents[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg.mean
        if len(self.latents) > 64:
            self.latents.pop(next(iter(self.latents)))

    def _on_reward(self, data: bytes) -> None:
        msg = cdr.read_reward(data)
        self.rewards[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = float(msg.reward)
        if len(self.rewards) > 64:
            self.rewards.pop(next(iter(self.rewards)))

    @staticmethod
    def _stamp(state) -> tuple[int, int]:
        return (state.header.stamp.sec, state.header.stamp.nanosec)

    def ready(self, key) -> bool:
        if key not in self.states:
            return False
        if self.latent:
            stamp = self._stamp(self.states[key])
            return stamp in self.latents and stamp in self.rewards
        return key in self.features

    def send(self, shift: np.ndarray) -> tuple[int, int]:
        self.pub.publish(self.commands.command(self.step, shift))
        return (self.episode_id, self.step + 1)

    def take(self, key):
        """(observation, cell_state, latent reward or None) of step ``key``."""
        self.episode_id, self.step = key
        state = self.states[key]
        if self.latent:
            stamp = self._stamp(state)
            return self.latents[stamp], state, self.rewards[stamp]
        return self.features[key], state, None


class GraphCells:
    """One client node and executor over the cells in ``namespaces``."""

    def __init__(self, namespaces: list[str], timeout: float = 20.0, context=None, executor=None,
                 latent: bool = False, world: str = "kuka", busy_wait: float = 0.0):

        self._own = context is None
        if self._own:
            context = rclpy.Context()
            ros_init(context=context)
        self.context = context
        self.executor = executor or SingleThreadedExecutor(context=context)
        self.node = Node("graph_env", context=context)
        self.executor.add_node(self.node)
        self.cells = [CellClient(self.node, ns, latent, world) for ns in namespaces]
        self.timeout = timeout
        # The lockstep hot path waits on the step subscriptions alone (cell_base.ros.fast_spin): an executor's
        # spin_once walks every entity and builds a wait set and a timer per call, ~0.3 ms, 2-3 times a step.
        # Resets and discovery stay with the executor. A caller's executor may spin other nodes too (a
        # sim_node in the same process): then it keeps spinning them.

        self._waiter = None if executor else SubscriptionWaiter(context, [s for c in self.cells for s in c.subscriptions],
                                                                busy_wait=busy_wait)

    def spin_until(self, predicate, what: str) -> None:
        """Take the cells' step messages until ``predicate()`` holds (GraphError after ``timeout`` s)."""
        if self._waiter is None:
            return self.spin_executor_until(predicate, what)
        deadline = time.monotonic() + self.timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                raise GraphError(f"no answer within {self.timeout} s: {what}")
            self._waiter.wait(min(left, 0.5))

    def spin_executor_until(self, predicate, what: str) -> None:
        """As spin_until, through the executor (graph events, service responses)."""
        deadline = time.monotonic() + self.timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise GraphError(f"no answer within {self.timeout} s: {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_cells(self) -> None:
        for c in self.cells:
            self.spin_executor_until(lambda c=c: c.reset_client.service_is_ready() and c.pub.get_subscription_count() > 0,
                            f"cell {c.namespace} (is a sim_node running there in lockstep?)")

    def reset(self, index: int, seed: int | None, env_kwargs: dict):

        c = self.cells[index]
        req = c.ResetCell.Request(task=env_kwargs.get("task", ""), layout=env_kwargs.get("layout", ""),
                                  tower_height=int(env_kwargs.get("tower_height", 0)),
                                  observation_space="" if env_kwargs.get("observation_space") == "images"
                                  else env_kwargs.get("observation_space", ""))
        if seed is not None:
            req.use_seed, req.seed = True, int(seed)
        self.spin_executor_until(c.reset_client.service_is_ready, f"reset service of {c.namespace}")
        for _ in range(2):  # a request or response lost in DDS discovery: ask once more (same seed, same episode)
            future = c.reset_client.call_async(req)
            rclpy.spin_until_future_complete(self.node, future, executor=self.executor, timeout_sec=self.timeout)
            if future.done():
                break
            c.reset_client.remove_pending_request(future)
        if not future.done():
            raise GraphError(f"cell {c.namespace}: reset did not answer within {self.timeout} s, twice")
        res = future.result()
        if not res.success:
            raise GraphError(f"cell {c.namespace} refused the reset: {res.message}")
        key = (res.episode_id, res.step)
        self.spin_until(lambda: c.ready(key), f"step 1 of episode {res.episode_id} from {c.namespace}")
        return c.take(key), int(res.seed)

    def close(self) -> None:

        if self._waiter is not None:
            self._waiter.close()
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        if self._own:
            self.executor.shutdown()
            rclpy.try_shutdown(context=self.context)
            self.context.destroy()


def _outcome(state, features: np.ndarray, size: int, latent_reward: float | None = None):
    status = int(state.status)
    terminated = status in (STATUS_SUCCESS, STATUS_FAILURE)
    truncated = status == STATUS_TRUNCATED
    info = {"status": contract.STATUS_NAMES[status],
            "reason": state.status_reason, "step": int(state.step), "block_displacement": state.block_displacement,
            "seed": int(state.seed), "episode_id": int(state.episode_id)}
    if TASK_RULES[state.task].goal_images:  # the state-space test of the in-process cell's info["at_goal"]
        g, p = state.goal, state.gripper_pose.position
        info["at_goal"] = at_goal(state.world, (p.x, p.y, p.z), (g.x, g.y, g.z))
    if terminated or truncated:
        success = episode_success(info["status"], info.get("at_goal"))
        disp = float(state.block_displacement)
        info["episode_metrics"] = {"success": success, "trace": int(state.step) - 1, "displacement": disp,
                                   "displacement_success": disp if success else None, "seed": info["seed"],
                                   "outcome": info["status"], "reason": info["reason"]}
        info["is_success"] = success
    obs = np.zeros(size, dtype=np.float32)
    obs[: features.size] = features  # ``all`` padded as in rl_agent.envs.PadBlocks
    return obs, float(state.reward if latent_reward is None else latent_reward), terminated, truncated, info


def _obs_size(env_kwargs: dict, all_max_blocks: int) -> int:

    return observation_size(env_kwargs, all_max_blocks)


class GraphEnv(gym.Env):
    """One cell of the graph as a gymnasium environment (same spaces and semantics as CellEnv)."""

    metadata = {"render_modes": []}

    def __init__(self, namespace: str = "", env_kwargs: dict | None = None, all_max_blocks: int = 19,
                 timeout: float = 20.0, cells: GraphCells | None = None, busy_wait: float = 0.0):
        self.env_kwargs = dict(env_kwargs or {})
        self.graph = cells or GraphCells([namespace], timeout, busy_wait=busy_wait)
        self._owns_graph = cells is None
        self.size = _obs_size(self.env_kwargs, all_max_blocks)
        self.action_scale = np.asarray(DEFAULT_SCALE["kuka"], dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.size,), dtype=np.float32)
        self.graph.wait_for_cells()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        (features, state, _), _ = self.graph.reset(0, seed, self.env_kwargs)
        obs, _, _, _, info = _outcome(state, features, self.size)
        return obs, info

    def step(self, action):
        c = self.graph.cells[0]
        shift = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0) * self.action_scale
        key = c.send(shift)
        self.graph.spin_until(lambda: c.ready(key), f"step {key[1]} of episode {key[0]} from {c.namespace}")
        features, state, _ = c.take(key)
        return _outcome(state, features, self.size)

    def close(self):
        if self._owns_graph:
            self.graph.close()
