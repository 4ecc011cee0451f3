"""The Reacher world of section 4.4.2: a planar 2-joint arm, no friction or inertia, one camera.

Action: shifts (w1, w2) of the two joint angles; the next configuration is
(alpha + w1, beta + w2), with beta clipped to the elbow's range ([-3, 3] rad; ``reacher_bounds``,
:data:`BOUNDS`) and alpha wrapped (``open``) or clipped to [-pi, pi] (``thesis``). With no
inertia the arm is kinematic: the configuration is set, not driven through motors.
The goal is a configuration given as an image (rendered at reset): random (``goal=random``)
or always (``reacher_goal_base``, 1 rad) (``goal=fixed``; the base at 0 by default). The start is random too,
or, with ``reach_distance`` = d degrees (Table 4.2's rows), the goal's configuration with the bottom joint
turned by +-d degrees (sign at random; the elbow as the goal's; with ``thesis`` bounds the other sign where the
first would pass the bottom joint's stop), or, with ``reacher_start=across_stop``, turned d degrees past the
stop nearer the goal (the direct path blocked, the legal one 360 - d degrees). ``reach_terminate=false`` runs to
``max_steps`` (``info["at_goal"]`` says whether the fingertip is within the tolerance). The episode
succeeds (terminates) when the fingertip is within ``reacher_success_tolerance`` of the
goal fingertip; truncation gives no penalty (C = 0, the same rule as the Kuka world).
Hand-crafted reward, ``reacher_reward``:

- ``shaped`` (default): -10 |tip - tip_goal|^2, plus C = +50 on success (eq. 3.8's form);
- ``distance``: eq. 4.1, R = -d(s_t, s_g), the distance in the *state* space (the joint
  angles, with the base angle's difference wrapped to [-pi, pi)), and no success bonus:
  the hand-crafted baseline the thesis compares the state-similarity reward with (section 4.5).
"""
from __future__ import annotations

import hashlib
import os

import numpy as np

from cell_base.paths import cache_root
from kuka_sim.bullet import pybullet_data
from kuka_sim.cameras import REACHER_CAMERAS, Backdrop, hide
from kuka_sim.cell import CellBase, StepResult
from kuka_sim.config import CellConfig
from kuka_sim.reward import SUCCESS_BONUS

ELBOW_LIMIT = 3.0
BOUNDS = {"open": (True, ELBOW_LIMIT), "thesis": (False, np.pi / 2)}
"""``reacher_bounds`` -> (whether the bottom joint wraps, the elbow's limit in rad); see CellConfig.reacher_bounds."""
LINK = 0.1
TIP = 0.11
FIXED_GOAL = (0.0, 1.0)
# What the camera sees (the arm is kinematic: geometry and colour are for the pictures only). pybullet_data's
# reacher.xml draws 1 cm capsules that the TinyRenderer shows grey on a white-and-blue floor: in 128x128 images
# the arm covered about 2% of the pixels and VAEs trained on them learned to draw the floor without it. The
# links are drawn 2.2 cm thick in two strong colours (the VAE can tell the base link from the elbow link), and
# the fingertip as a 2.5 cm sphere.
LINK_RADIUS, TIP_RADIUS = 0.022, 0.025
COLOURS = {"link0": (0.85, 0.1, 0.1, 1.0), "link1": (0.1, 0.1, 0.1, 1.0), "fingertip": (0.1, 0.75, 0.2, 1.0)}


def visible_mjcf() -> str:
    """pybullet_data's reacher.xml with the thicker links (written once to the cache folder)."""


    text = open(os.path.join(pybullet_data.getDataPath(), "mjcf/reacher.xml")).read()
    for name in ("link0", "link1"):
        text = text.replace(f'name="{name}" rgba="0.0 0.4 0.6 1" size=".01"', f'name="{name}" rgba="0.0 0.4 0.6 1" '
                            f'size="{LINK_RADIUS}"')
    text = text.replace('name="fingertip" pos="0 0 0" rgba="0.0 0.8 0.6 1" size=".01"',
                        f'name="fingertip" pos="0 0 0" rgba="0.0 0.8 0.6 1" size="{TIP_RADIUS}"')
    path = cache_root() / f"reacher-{hashlib.sha256(text.encode()).hexdigest()[:12]}.xml"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return str(path)


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def state_distance(q: np.ndarray, q_goal: np.ndarray, base_wraps: bool = True) -> float:
    """d(s, s_g) of eq. 4.1 in the configuration space: the base angle's difference wraps where the joint does
    (``reacher_bounds`` open), the elbow's never."""
    d = np.asarray(q, dtype=np.float64) - np.asarray(q_goal, dtype=np.float64)
    return float(np.hypot(wrap(d[0]) if base_wraps else d[0], d[1]))


def fingertip(q: np.ndarray) -> np.ndarray:
    """Fingertip (x, y) of configuration q = (alpha, beta)."""
    a, b = float(q[0]), float(q[1])
    return np.array([LINK * np.cos(a) + TIP * np.cos(a + b), LINK * np.sin(a) + TIP * np.sin(a + b)])


def _load_world(c) -> tuple[list[int], dict[str, tuple[int, int]]]:
    """Load the Reacher world (visible_mjcf) into client ``c`` with the original task's target ball inside the
    root cylinder (the goal is an image); returns (its bodies, joint name -> (body, index))."""
    bodies = c.loadMJCF(visible_mjcf())
    joints = {c.getJointInfo(b, j)[1].decode(): (b, j) for b in bodies for j in range(c.getNumJoints(b))}
    for name in ("target_x", "target_y"):
        c.resetJointState(*joints[name], 0.0)
    return bodies, joints


def _load_static(c) -> None:
    """The bodies of the Reacher world that never move (floor, walls, root, the hidden target), as
    ``ReacherCell`` loads them, without the arm."""
    _, joints = _load_world(c)
    c.removeBody(joints["joint0"][0])


_STATIC = Backdrop(_load_static)  # kuka_sim.cameras.Backdrop


class ReacherCell(CellBase):
    world = "reacher"
    cameras = REACHER_CAMERAS
    action_size = 2

    def __init__(self, config=None):

        super().__init__(config or CellConfig(world="reacher", task="reach", layout="free", observation_space="images"))
        self.q = np.zeros(2)
        self.q_goal = np.zeros(2)
        self.body = -1

    def backdrop(self) -> Backdrop:
        return _STATIC

    def _build_episode(self) -> None:
        c = self.client
        bodies, joints = _load_world(c)
        self.body = joints["joint0"][0]
        self.joints = {name: j for name, (b, j) in joints.items() if b == self.body}
        for j in range(c.getNumJoints(self.body)):
            link = c.getJointInfo(self.body, j)[12].decode()
            if link in ("body0", "body1", "fingertip"):
                c.changeVisualShape(self.body, j, rgbaColor=COLOURS[{"body0": "link0", "body1": "link1"}.get(link, link)])
        if self.static_backdrop:  # the camera draws the floor, walls, root and target from _STATIC
            hide(c, [b for b in bodies if b != self.body])
            self._backdrop_on = True
        cfg = self.config
        elbow = self.elbow_limit
        self.q = np.array([self.rng.uniform(-np.pi, np.pi), self.rng.uniform(-elbow, elbow)])
        self.q_goal = np.array([self.rng.uniform(-np.pi, np.pi), self.rng.uniform(-elbow, elbow)])
        if cfg.goal == "fixed":
            self.q_goal = np.array([np.radians(cfg.reacher_goal_base), FIXED_GOAL[1]], dtype=np.float64)
        if cfg.reach_distance > 0 and cfg.reacher_start == "across_stop":
            self.q = np.array([self._start_across_stop(np.radians(cfg.reach_distance)), self.q_goal[1]])
        elif cfg.reach_distance > 0:
            sign = 1.0 if self.rng.random() < 0.5 else -1.0
            self.q = np.array([self._start_base(sign * np.radians(cfg.reach_distance)), self.q_goal[1]])
        self._apply(self.q)

    @property
    def base_wraps(self) -> bool:
        return BOUNDS[self.config.reacher_bounds][0]

    @property
    def elbow_limit(self) -> float:
        return BOUNDS[self.config.reacher_bounds][1]

    def _start_base(self, turn: float) -> float:
        """The bottom joint's start ``turn`` rad from the goal's: wrapped, or (a joint with stops) the opposite
        turn where this one would pass a stop."""
        if self.base_wraps:
            return float(wrap(self.q_goal[0] + turn))
        start = self.q_goal[0] + turn
        return float(start if -np.pi <= start <= np.pi else self.q_goal[0] - turn)

    def _start_across_stop(self, turn: float) -> float:
        """The bottom joint's start ``turn`` rad past the stop nearer the goal (CellConfig.reacher_start
        ``across_stop``); a random goal is first moved to within ``turn`` of a stop, a random one of the two."""
        if self.config.goal != "fixed":
            side = 1.0 if self.rng.random() < 0.5 else -1.0
            self.q_goal[0] = side * self.rng.uniform(np.pi - turn, np.pi)
        side = 1.0 if self.q_goal[0] >= 0 else -1.0
        return float(self.q_goal[0] + side * turn - side * 2 * np.pi)

    def _apply(self, q: np.ndarray) -> None:
        self.client.resetJointState(self.body, self.joints["joint0"], float(q[0]))
        self.client.resetJointState(self.body, self.joints["joint1"], float(q[1]))

    def _step(self, action: np.ndarray) -> StepResult:
        with np.errstate(over="ignore", invalid="ignore"):
            q = self.q + action
        base = wrap(q[0]) if self.base_wraps else np.clip(q[0], -np.pi, np.pi)
        self.q = np.array([base, np.clip(q[1], -self.elbow_limit, self.elbow_limit)])
        self._apply(self.q)
        self.sim_time += 0.01  # one control period of the original Reacher
        dist = float(np.linalg.norm(fingertip(self.q) - fingertip(self.q_goal)))
        success = dist <= self.config.reacher_success_tolerance and self.config.reach_terminate
        if self.config.reacher_reward == "distance":
            reward = -state_distance(self.q, self.q_goal, self.base_wraps)
        else:
            reward = -10.0 * dist**2 + (SUCCESS_BONUS if success else 0.0)
        return StepResult(0, reward, success, False, "success" if success else "running",
                          f"fingertip {dist:.3f} m from the goal" if success else "")

    def _pose_goal(self) -> None:
        self._apply(self.q_goal)

    def robot_body(self) -> int:
        return self.body

    def goal_position(self) -> np.ndarray:
        return np.array([*fingertip(self.q_goal), 0.01])

    @staticmethod
    def feature_size(config) -> int:
        """The length of the feature vector: 8 (see :meth:`features`)."""
        return 8

    def features(self, space: str | None = None) -> np.ndarray:
        """``none``: (cos, sin) of both joints, fingertip (x, y) and goal fingertip (x, y): 8 values."""
        return np.concatenate([np.cos(self.q), np.sin(self.q), fingertip(self.q), fingertip(self.q_goal)]).astype(np.float32)

    def joint_state(self):
        return ["joint0", "joint1"], self.q.copy(), np.zeros(2)

    def state_vector(self) -> np.ndarray:
        """The true state that a latent is probed for (perception_vae.evaluate): (cos, sin) of both joints."""
        return np.concatenate([np.cos(self.q), np.sin(self.q)])

    def _info(self) -> dict:
        return {"seed": self.seed, "step": self.step_index, "q": self.q.copy(), "q_goal": self.q_goal.copy(),
                "distance": float(np.linalg.norm(fingertip(self.q) - fingertip(self.q_goal))),
                "angle_distance": state_distance(self.q, self.q_goal, self.base_wraps),
                "at_goal": bool(np.linalg.norm(fingertip(self.q) - fingertip(self.q_goal))
                                <= self.config.reacher_success_tolerance)}
