"""The Kuka cell's tasks (section 3.4, and Reach of section 4.4.1; the module docstring of
``kuka_sim.kuka`` gives each one's layout and end conditions).

A task (panda-gym's Task) owns what differs between them: the scene it lays out and the arm's start,
where X_goal is, the blocks the sensing sphere sees, the step's reward (eq. 3.8; Reach eq. 4.1), the
end check and its scripted finish (Pick's grasp and lift, Place's release and retreat), and the pose of
its goal images. It acts on the scene through its cell (``kuka_sim.kuka.KukaCell``), which owns the
robot, the blocks and the measurements. The cell builds its task from ``config.task`` at each reset
(``TASKS``): nothing else in the cell asks which task it runs.
"""
from __future__ import annotations

import numpy as np

from kuka_sim.config import TASK_RULES
from kuka_sim.iiwa import FINGER_OPEN
from kuka_sim.reward import block_configs, hand_crafted_reward

BLOCK = 0.05
WORKSPACE = np.array([[0.3, -0.35, 0.02], [0.75, 0.35, 0.55]])
GOAL_REGION = np.array([[0.45, -0.15], [0.65, 0.15]])
PICK_START = np.array([0.45, 0.0, 0.35])
REACH_FIXED_GOAL = np.array([0.55, 0.0, 0.3])
REACH_REGION = np.array([[0.45, -0.15, 0.2], [0.65, 0.15, 0.4]])
REACH_TOWER_CLEARANCE = 0.1  # x-y distance between the reach goal and the tower, metres
PLACE_ABSOLUTE_START = np.array([0.45, 0.0, 0.55])
LIFT = 0.1
BLUE = (0.1, 0.3, 0.9, 1.0)
RED = (0.9, 0.1, 0.1, 1.0)
SIDES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
SIDE_NAMES = ("+x", "-x", "+y", "-y")  # of SIDES: where a Pick tower stands, seen from the goal block (world axes)


class Task:
    """What the tasks share: the hand-crafted reward on the tower's disturbance, and no extra info."""

    name = ""

    def __init__(self, cell):
        self.cell = cell

    @property
    def holds_goal_block(self) -> bool:
        """Whether the arm holds the goal block from the start (the sensing sphere then does not see it):
        ``kuka_sim.config.TASK_RULES``."""
        return TASK_RULES[self.name].holds_goal_block

    @staticmethod
    def n_blocks(config) -> int:
        """How many blocks the task's scene holds (the size of the ``all`` and ``none`` feature vectors)."""
        return 1 + config.tower_height

    def lay_out(self, centre: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Add the episode's blocks around ``centre`` (drawn in the goal region); (arm start, yaw, finger)."""
        raise NotImplementedError

    def take_start(self) -> None:
        """After the arm is at its start pose: whatever the task's start holds (Place: the red block)."""

    def goal_position(self) -> np.ndarray:
        raise NotImplementedError

    def reward(self, outcome: str) -> float:
        """Eq. 3.8: toward X_goal, minus the tower's disturbance, plus C at the end."""
        c = self.cell
        pos, quat = c.block_poses()
        tower = c.tower
        return hand_crafted_reward(self.goal_position(), c.grasp_point(), block_configs(pos, quat)[tower],
                                   c.start_configs[tower], c.config.lam, outcome, c.config.chi)

    def check_end(self) -> tuple[str, str]:
        """(``running``, ``success`` or ``failure``, why); a success runs the task's scripted finish first."""
        raise NotImplementedError

    def info(self) -> dict:
        return {}

    def goal_pose(self) -> tuple[float, float]:
        """(yaw, finger opening) of the arm in the goal images."""
        return self.cell.robot.target_yaw, FINGER_OPEN


class Pick(Task):
    """The goal block beside a tower (``tower``; ``row``: between two), grasped and lifted."""

    name = "pick"

    @staticmethod
    def n_blocks(config) -> int:
        return 1 + config.tower_height * (2 if config.layout == "row" else 1)

    def lay_out(self, centre):
        c, rng = self.cell, self.cell.rng
        c.goal_block = c.add_block((centre[0], centre[1], BLOCK / 2), BLUE)
        picked = [int(rng.integers(4))] if c.config.layout == "tower" else list((0, 1) if rng.integers(2) == 0 else (2, 3))
        c.tower_sides = tuple(SIDE_NAMES[k] for k in picked)
        for side in SIDES[picked]:
            c.stack_tower(centre + side * (BLOCK + c.config.tower_gap))
        return PICK_START, 0.0, FINGER_OPEN

    def goal_position(self):
        return self.cell.block_poses()[0][self.cell.goal_block].copy()

    def check_end(self):
        c = self.cell
        goal = c.block_poses()[0][c.goal_block]
        if np.linalg.norm(c.grasp_point() - goal) <= c.config.grasp_tolerance:
            return self.grasp_and_lift()
        moved = np.linalg.norm(goal[:2] - c.start_positions[c.goal_block][:2])
        if moved > BLOCK or goal[2] < 0.0:
            return "failure", f"goal block pushed {moved:.3f} m from its start"
        return "running", ""

    def grasp_and_lift(self) -> tuple[str, str]:
        """The scripted finish: close the fingers, attach the block, lift ``LIFT``; success if it rose half that."""
        c, robot = self.cell, self.cell.robot
        z0 = c.block_poses()[0][c.goal_block][2]
        robot.finger = 0.0
        robot.drive()
        c.settle(min_steps=40, max_steps=120)
        c.attach(c.goal_block)
        c.move(c.grasp_point() + (0.0, 0.0, LIFT))
        rise = c.block_poses()[0][c.goal_block][2] - z0
        if rise >= LIFT / 2:
            return "success", f"goal block grasped and lifted {rise:.3f} m"
        return "failure", f"grasp closed but the block rose only {rise:.3f} m"


class Place(Task):
    """The held red block put on top of a tower; the start fixed (``absolute``) or above the goal (``relative``)."""

    name = "place"

    def lay_out(self, centre):
        c, rng = self.cell, self.cell.rng
        c.stack_tower(centre)
        goal = np.array([centre[0], centre[1], BLOCK / 2 + c.config.tower_height * BLOCK])
        if c.config.layout == "absolute":
            return PLACE_ABSOLUTE_START, 0.0, 0.0
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        elevation = rng.uniform(np.radians(30.0), np.radians(90.0))
        direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                              np.sin(elevation)])
        return np.clip(goal + c.config.relative_radius * direction, WORKSPACE[0], WORKSPACE[1]), 0.0, 0.0

    def take_start(self):
        c = self.cell
        c.goal_block = c.add_block(tuple(c.grasp_point()), RED)
        c.attach(c.goal_block)

    def goal_position(self):
        top = self.cell.block_poses()[0][self.cell.tower[-1]]
        return np.array([top[0], top[1], top[2] + BLOCK])

    def check_end(self):
        c = self.cell
        if c.tower_moved():
            return "failure", "tower toppled"
        if np.linalg.norm(c.block_poses()[0][c.goal_block] - self.goal_position()) <= c.config.place_tolerance:
            return self.release()
        return "running", ""

    def release(self) -> tuple[str, str]:
        """The scripted finish: open the fingers, let go, retreat ``LIFT``; success if the block rests on the
        standing tower."""
        c, robot = self.cell, self.cell.robot
        goal = self.goal_position()
        robot.finger = FINGER_OPEN
        robot.drive()
        c.settle(min_steps=20, max_steps=60)
        robot.detach()
        c.settle(min_steps=20)
        c.move(c.grasp_point() + (0.0, 0.0, LIFT))
        off = np.linalg.norm(c.block_poses()[0][c.goal_block] - goal)
        if c.tower_moved():
            return "failure", "tower toppled on release"
        if off > BLOCK / 2:
            return "failure", f"released block ended {off:.3f} m from the goal"
        return "success", f"block placed {off:.3f} m from the goal"

    def goal_pose(self):
        return self.cell.robot.target_yaw, 0.0


class Reach(Task):
    """A goal pose of the grasp point (the goal images show it), a tower clear of it; reward eq. 4.1."""

    name = "reach"

    @staticmethod
    def n_blocks(config) -> int:
        return config.tower_height

    def __init__(self, cell):
        super().__init__(cell)
        self.goal = REACH_FIXED_GOAL.copy()

    def lay_out(self, centre):
        c, rng = self.cell, self.cell.rng
        self.goal = REACH_FIXED_GOAL.copy() if c.config.goal == "fixed" else rng.uniform(REACH_REGION[0], REACH_REGION[1])
        for _ in range(1000):  # the tower stands clear of the goal
            if np.linalg.norm(centre - self.goal[:2]) >= REACH_TOWER_CLEARANCE:
                break
            centre = rng.uniform(GOAL_REGION[0], GOAL_REGION[1])
        c.stack_tower(centre)
        r = c.config.reach_distance if c.config.reach_distance > 0 else rng.uniform(1.0, 5.0)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        return np.clip(self.goal + r * BLOCK * direction, WORKSPACE[0], WORKSPACE[1]), 0.0, FINGER_OPEN

    def goal_position(self):
        return self.goal.copy()

    def distance(self) -> float:
        return float(np.linalg.norm(self.cell.grasp_point() - self.goal))

    def reward(self, outcome):  # eq. 4.1
        return -self.distance()

    def check_end(self):
        dist = self.distance()
        if dist <= self.cell.config.reach_tolerance and self.cell.config.reach_terminate:
            return "success", f"grasp point {dist:.3f} m from the goal"
        return "running", ""

    def info(self):
        return {"at_goal": bool(self.distance() <= self.cell.config.reach_tolerance)}

    def goal_pose(self):
        return 0.0, FINGER_OPEN  # the goal pose has the start's yaw


TASKS: dict[str, type[Task]] = {task.name: task for task in (Pick, Place, Reach)}
"""The Kuka world's tasks by ``CellConfig.task``."""
