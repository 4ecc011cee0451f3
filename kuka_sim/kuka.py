"""The Chapter 3 world: a Kuka IIWA with a 2-finger gripper on a table, cube blocks, Pick and Place.

Coordinates: world frame, metres; the table top is the plane z = 0 and the arm's base
stands on it at (-0.1, 0, 0). A block is a 0.05 m cube (``cube_small.urdf``). The table
stands on an invisible floor at z = -0.626: a block knocked off the table rests there.

Action (section 3.2.1): a shift (dx, dy, dz, dyaw). The new target is the *measured*
grasp point plus the shift, ``u_{t+1} = u_t + delta``, and likewise for yaw. Shifts are
not bounded, but the target is clipped to the reachable workspace box ``WORKSPACE``
(x in [0.3, 0.75], y in [-0.35, 0.35], z in [0.02, 0.55] for the grasp point): an
unreachable target moves the gripper to the nearest point of the box (and within it
inverse kinematics does its best: the arm ends where its joints allow, and the next
shift starts from where it really is).

Grasp point X_grip (``grasp_point``): ``link`` (the first default; the bundled latent
policy was trained with it) is 0.25 m below the last arm link's origin. The fingers of
``kuka_with_gripper2.sdf`` do not hang under that point: their midpoint is 2.4 cm off it,
along the gripper's own y axis (world +y at the reset yaw), so with ``link`` the fingers
reach 2.4 cm further toward one side than the grasp point says, and a tower on that side
(+y at yaw 0) is in their way where one on the other side is not. ``fingers`` (the default) puts X_grip
midway between the finger tips (x-y; same height), where a grasped block sits, and inverse
kinematics aims the link so that this point reaches the target at the target yaw.

Yaw: ``gripper_yaw`` is the direction, in the world x-y plane, of the axis from the left
to the right finger tip (pi at reset). A positive ``dyaw`` turns the gripper
counter-clockwise seen from above (about world +z, as ``GripperShift.msg`` says): the
gripper's joint points down, so it turns by *minus* dyaw about its own axis. The gripper
joint is continuous, so dyaw is wrapped to [-pi, pi) (a turn of 2 pi + 0.1 is the turn of
0.1, the short way round) and added to the *measured* yaw, not to the previous target.
The arm always points down; its
seven joints follow inverse kinematics under position motors, so it can bump, push and
topple blocks. A step simulates until the arm and blocks have settled or
``substeps_max`` substeps (1/240 s each) have passed, then the world freezes.

Tasks (section 3.4) and their end conditions:

- *Pick* (``tower``: a tower of ``tower_height`` blocks adjacent to a random side of the
  blue goal block; ``row``: towers on two opposite sides). The goal block lies anywhere
  in x in [0.45, 0.65], y in [-0.15, 0.15]; the arm starts at a fixed pose.
  X_goal is the goal block's centre.
  Success: the grasp point comes within ``grasp_tolerance`` of the goal block centre;
  the script then closes the fingers, attaches the block and lifts 0.1 m; success
  requires the block to rise at least 0.05 m.
  Failure: the lift did not raise the block, or the goal block was pushed more than one
  block size from where it started, or off the table. Toppling the tower is not a
  failure (as in the thesis's tables); it shows in the block displacement and in
  ``info["toppled"]``.
- *Place*: the arm holds the red block; the goal X_goal is where its centre rests on top
  of a tower of ``tower_height`` blocks anywhere in x in [0.45, 0.65], y in [-0.15, 0.15].
  ``absolute``: the arm starts with the grasp point at (0.45, 0, 0.55);
  ``relative``: on the upper half-sphere of radius ``relative_radius`` around X_goal
  (elevation at least 30 degrees). Deviation, measured (a one-off probe, 60 seeds per
  height, held block's distance to X_goal after reset; test_cell asserts its bounds),
  ``grasp_point=fingers``: on the sphere (within 1 cm) for every start of towers 1..3;
  off it in 1, 2, 4, 6, 33 and 47 of 60 starts for 4..9, with mean distances 0.151,
  0.150, 0.149, 0.147, 0.138 and 0.112 m (nearest 0.049 m, farthest 0.177 m); ``link``:
  59/60 on it for 4..5, off in 5, 13, 36 and 53 of 60 for 6..9, means 0.149, 0.144,
  0.129 and 0.098 m (nearest 0.023 m).
  The tall towers' half-sphere lies above z = 0.55 or beyond the arm's reach there (the
  grasp point cannot get within 1 cm of (0.65, 0.15, 0.55), nor above z = 0.6 anywhere
  near the goal region), so those starts are clipped to the workspace and end where
  inverse kinematics gets: mostly closer to the goal (with ``fingers``, where the arm
  cannot keep the gripper pointing down, the tilted fingers may also end up to 2.7 cm
  farther than r). ``place 4 on 8/9`` start off the sphere, mostly nearer than r.
  Success: the held block comes within ``place_tolerance`` of X_goal; the script opens
  the fingers, releases and retracts; success requires the block to rest on the tower
  (centre within half a block of X_goal) and the tower to stand.
  Failure: the tower toppled (any tower block moved more than half a block), or the
  released block did not stay on the tower.
- *Reach* (section 4.4.1; the goal is a pose shown as the two goal images): a tower of
  ``tower_height`` grey blocks stands in the goal region, at least 0.1 m (in x-y) from the
  goal. X_goal is the goal grasp point: ``goal=fixed`` (0.55, 0, 0.3), ``goal=random``
  uniform in x in [0.45, 0.65], y in [-0.15, 0.15], z in [0.2, 0.4]. The arm starts with
  its grasp point r blocks from X_goal (``reach_distance``; 0 draws r uniformly from
  [1, 5]) along a direction uniform on the sphere, clipped to the workspace (so a start
  may be nearer than r: ``info["start_distance"]`` is the true one), fingers open, the
  gripper's yaw as in Pick. Success (state space, for evaluation only): the grasp point
  within ``reach_tolerance`` (0.025 m, half a block) of X_goal (``reach_terminate=false``:
  the episode goes on to ``max_steps`` and succeeds when its last observation is at the
  goal, ``info["at_goal"]``). No failure: toppling the
  tower shows in the block displacement. The hand-crafted reward is eq. 4.1,
  R = -||u_t - X_goal|| (metres, the ``none`` state's distance; no bonus), the baseline of
  section 4.5.
- All: the episode is truncated after ``max_steps`` observations. The terminal reward
  gets C = +50 on success and C = -1 on failure (eq. 3.8). Truncation (running out of
  steps) is neither: C = 0, in both worlds (the thesis gives -1 "if the task has failed",
  and a truncated episode did not fail, it ended; success and failure are the only
  terminal outcomes, ``truncated`` is kept apart as gymnasium asks).
"""
from __future__ import annotations

import os

import numpy as np

from kuka_sim import features as feat
from kuka_sim.bullet import pybullet_data
from kuka_sim.cameras import KUKA_CAMERAS, Backdrop, hide
from kuka_sim.cell import CellBase, StepResult
from kuka_sim.frames import Frame
from kuka_sim.iiwa import FINGER_OPEN, Iiwa
from kuka_sim.reward import block_configs, displacement
from kuka_sim.tasks import BLOCK, GOAL_REGION, PICK_START, SIDE_NAMES, SIDES, TASKS, WORKSPACE, Task

__all__ = ["BLOCK", "FINGER_OPEN", "FLOOR_Z", "SIDES", "SIDE_NAMES", "WORKSPACE", "KukaCell"]

TABLE_POS = (0.5, 0.0, -0.626)
FLOOR_Z = -0.626  # the floor the table stands on
GREY = (0.75, 0.7, 0.6, 1.0)


def _load_table(c) -> int:
    return c.loadURDF(os.path.join(pybullet_data.getDataPath(), "table/table.urdf"), TABLE_POS, useFixedBase=True)


# the table alone, as the cameras see it: the Kuka cell draws it from here (kuka_sim.cameras.Backdrop)
_TABLE = Backdrop(_load_table)


class KukaCell(CellBase):
    """The Kuka block cell: the robot (``kuka_sim.iiwa.Iiwa``), the blocks, and the episode's task
    (``kuka_sim.tasks``). See the module docstring for the world, tasks and end conditions."""

    world = "kuka"
    cameras = KUKA_CAMERAS
    action_size = 4

    def __init__(self, config=None):
        super().__init__(config)
        self._data = pybullet_data.getDataPath()
        self.robot = Iiwa(self.client)
        self.robot.target = PICK_START.copy()
        self.task: Task = TASKS[self.config.task](self)
        self.blocks: list[int] = []
        self.goal_block = -1  # index into self.blocks
        self.tower: list[int] = []  # indices of tower blocks (the blocks whose disturbance counts)
        self.toppled = False
        self.tower_sides: tuple[str, ...] = ()  # Pick: the side(s) of the goal block its tower(s) stand on
        self._static = None  # (render_mesh, saveState id) of the loaded table, floor and arm; see _clear_world

    @staticmethod
    def feature_size(config) -> int:
        """The length of the feature vector of ``config``'s task and observation space."""
        return feat.observation_size(config.observation_space, TASKS[config.task].n_blocks(config),
                                     config.sens_meridians, config.sens_parallels)

    @property
    def arm(self) -> int:
        """The arm's PyBullet body."""
        return self.robot.body

    # -- building ---------------------------------------------------------------------
    reuse_static_world = True
    """Keep the table, floor and arm loaded between episodes (see ``_clear_world``); False rebuilds all."""

    def backdrop(self) -> Backdrop:
        return _TABLE

    def _clear_world(self) -> None:
        """The world without the episode's blocks, as it was right after the table, floor and arm loaded.

        Loading the arm's SDF and the table is two thirds of a reset (23 of 36 ms here), so they are
        loaded once per cell and saved (``saveState``); each reset removes the grasp constraint and
        the blocks (last first, so the next episode's blocks get the same body ids as in a fresh
        world) and restores that state. An episode is then the one a world built from scratch gives,
        bit for bit: same features, rewards and images after episodes that grasped, placed, toppled
        or used the other visual meshes (test_cell, against ``reuse_static_world = False``).
        A change of ``render_mesh`` or ``static_backdrop`` reloads everything.
        """
        c, static = self.client, self._static
        if not (self.reuse_static_world and static is not None
                and (static[0], self._backdrop_on) == (self.config.render_mesh, self.static_backdrop)):
            super()._clear_world()
            self._static = None
            return
        self.robot.detach()
        for uid in reversed(self.blocks):  # removeBody also drops the collision filter pairs a grasp set
            c.removeBody(uid)
        self.blocks = []
        c.restoreState(static[1])

    def _build_static(self) -> None:
        """Table, invisible floor and arm, loaded and saved once per cell (``_clear_world``)."""
        c = self.client
        table = _load_table(c)
        # the cameras draw the table from its backdrop (CellBase.render_camera); physics is unchanged
        if self.static_backdrop:
            hide(c, [table])
            self._backdrop_on = True
        # an invisible floor under the table: a block knocked off the table comes to rest there instead of
        # falling forever (which made every later step run the full substep cap); the cameras do not see it
        floor = c.loadURDF(os.path.join(self._data, "plane.urdf"), (0.0, 0.0, FLOOR_Z), useFixedBase=True)
        c.changeVisualShape(floor, -1, rgbaColor=(1.0, 1.0, 1.0, 0.0))
        self.robot.load(self._data, self.config.render_mesh)
        self._static = (self.config.render_mesh, c.saveState()) if self.reuse_static_world else None

    def _build_episode(self) -> None:
        if self._static is None:
            self._build_static()
        cfg, robot = self.config, self.robot
        robot.grasp_mode, robot.grasp_cid = cfg.grasp_point, -1
        self.task = TASKS[cfg.task](self)
        self.blocks, self.tower, self.goal_block = [], [], -1
        self.tower_sides = ()
        self.toppled = False
        centre = self.rng.uniform(GOAL_REGION[0], GOAL_REGION[1])
        start, yaw, finger = self.task.lay_out(centre)
        self.place_arm(start, yaw, finger)
        self.task.take_start()
        self._start_distance = float(np.linalg.norm(self.grasp_point() - self.goal_position()))
        robot.target, robot.target_yaw, robot.finger = np.array(start, dtype=np.float64), yaw, finger
        robot.drive()
        self.settle(min_steps=10)
        self.sim_time = 0.0
        pos, quat = self.block_poses()
        self.start_positions, self.start_configs = pos.copy(), block_configs(pos, quat)

    # -- the scene, for the tasks -------------------------------------------------------------
    def stack_tower(self, xy) -> None:
        """A tower of ``tower_height`` grey blocks at ``xy``, on the table."""
        for level in range(self.config.tower_height):
            self.tower.append(self.add_block((xy[0], xy[1], BLOCK / 2 + level * BLOCK), GREY))

    def add_block(self, pos, rgba) -> int:
        """A block at ``pos``; its index into ``blocks``."""
        uid = self.client.loadURDF(os.path.join(self._data, "cube_small.urdf"), pos)
        self.client.changeVisualShape(uid, -1, rgbaColor=rgba)
        self.blocks.append(uid)
        self.touch()
        return len(self.blocks) - 1

    def place_arm(self, grasp_target, yaw, finger) -> None:
        """The arm at a pose instantly: only at reset (and for goal images), never mid-episode."""
        self.robot.place(grasp_target, yaw, finger)
        self.touch()

    def attach(self, index: int) -> None:
        """The gripper grasps block ``index``."""
        self.robot.attach(self.blocks[index])

    def settle(self, min_steps: int = 8, max_steps: int | None = None) -> int:
        """Simulate until the arm and the blocks are still (or the cap). Returns substeps run."""
        c = self.client
        cap = self.config.substeps_max if max_steps is None else max_steps
        eps = self.config.settle_velocity
        n = 0
        while n < cap:
            self._simulate(4)
            n += 4
            if n < min_steps:
                continue
            if self.robot.speed() > eps:
                continue
            if all(np.linalg.norm(c.getBaseVelocity(b)[0]) <= eps for b in self.blocks):
                break
        return n

    def move(self, target: np.ndarray, yaw: float | None = None) -> int:
        """Drive the grasp point to ``target`` (clipped to the workspace) and settle; substeps run."""
        robot = self.robot
        robot.target = np.clip(target, WORKSPACE[0], WORKSPACE[1])
        if yaw is not None:
            robot.target_yaw = float(yaw)
        robot.drive()
        return self.settle()

    def tower_moved(self) -> bool:
        """Whether any tower block is more than half a block from where it started (toppled)."""
        pos, _ = self.block_poses()
        return bool(np.any(np.linalg.norm(pos[self.tower] - self.start_positions[self.tower], axis=1) > BLOCK / 2))

    # -- measuring ----------------------------------------------------------------------
    def grasp_point(self) -> np.ndarray:
        """X_grip, world frame: below the last arm link, or midway between the finger tips (``grasp_point``)."""
        return self.cached("grasp", self.robot.grasp_point).copy()

    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Grasp point, gripper orientation quaternion (xyzw) and yaw."""
        quat, yaw = self.cached("gripper", self.robot.orientation)
        return self.grasp_point(), quat.copy(), yaw

    def state_vector(self) -> np.ndarray:
        """The true state that a latent is probed for (perception_vae.evaluate): grasp point, the yaw as a
        5 cm vector (cos, sin), every block's position."""
        grip, _, yaw = self.gripper_pose()
        pos, _ = self.block_poses()
        return np.concatenate([grip, [0.05 * np.cos(yaw), 0.05 * np.sin(yaw)], pos.reshape(-1)])

    def block_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) and quaternions (n, 4) of every block (copies)."""
        pos, quat = self.cached("blocks", self._block_poses)
        return pos.copy(), quat.copy()

    def _block_poses(self) -> tuple[np.ndarray, np.ndarray]:
        poses = [self.client.getBasePositionAndOrientation(b) for b in self.blocks]
        pos = np.array([p for p, _ in poses], dtype=np.float64).reshape(-1, 3)
        quat = np.array([q for _, q in poses], dtype=np.float64).reshape(-1, 4)
        return pos, quat

    def robot_body(self) -> int:
        return self.robot.body

    def world_frames(self) -> list[Frame]:
        """``gripper`` (the grasp point, in the gripper's orientation), ``block_<i>`` and ``goal``."""
        grasp, quat, _ = self.gripper_pose()
        pos, quats = self.block_poses()
        return ([Frame("gripper", tuple(map(float, grasp)), tuple(map(float, quat)))]
                + [Frame(f"block_{i}", tuple(map(float, p)), tuple(map(float, q))) for i, (p, q) in enumerate(zip(pos, quats))]
                + super().world_frames())

    def goal_position(self) -> np.ndarray:
        return self.task.goal_position()

    def joint_state(self):
        return self.cached("joint_state", self.robot.joint_state)

    def features(self, space: str | None = None) -> np.ndarray:
        space = space or self.config.observation_space
        if space == "images":
            raise ValueError("the images space has no feature vector; use images()")
        grip, quat, yaw = self.gripper_pose()
        pos, bquat = self.block_poses()
        sensed = np.delete(pos, self.goal_block, axis=0) if self.task.holds_goal_block else pos
        cfg = self.config
        return feat.build_observation(space, self.goal_position(), grip, quat, yaw, pos, bquat, sensed,
                                      cfg.sens_meridians, cfg.sens_parallels, cfg.sens_r_max_blocks * BLOCK)

    def tower_displacement(self) -> float:
        pos, _ = self.block_poses()
        return displacement(pos[self.tower], self.start_positions[self.tower])

    def _info(self) -> dict:
        pos, _ = self.block_poses()
        moved = np.linalg.norm(pos[self.tower] - self.start_positions[self.tower], axis=1) if self.tower else np.zeros(0)
        self.toppled = self.toppled or bool(np.any(moved > BLOCK / 2))
        return {
            "seed": self.seed,
            "step": self.step_index,
            "goal": self.goal_position(),
            "grasp_point": self.grasp_point(),
            "grasped": self.robot.grasping,
            "block_displacement": float(moved.sum()),
            "toppled": self.toppled,
            "n_blocks": len(self.blocks),
            "distance": float(np.linalg.norm(self.grasp_point() - self.goal_position())),
            "start_distance": getattr(self, "_start_distance", float("nan")),
        } | self.task.info()

    # -- stepping -------------------------------------------------------------------------
    def _step(self, action: np.ndarray) -> StepResult:
        grip, _, _ = self.gripper_pose()
        joint_yaw = self.robot.yaw_joint()
        with np.errstate(over="ignore", invalid="ignore"):
            target = grip + action[:3]
            dyaw = float(np.mod(action[3] + np.pi, 2.0 * np.pi) - np.pi)
            yaw = joint_yaw - dyaw  # the joint axis points down: +dyaw about world z is -dyaw about it
        return self._end_step(self.move(target, yaw))

    def joint_targets(self, names: list[str], positions) -> dict[str, float]:
        """The arm's joints (``J0``..``J6``, within their limits) and the gripper's yaw joint (continuous) may be
        commanded; the fingers belong to the task's scripts."""
        return self.robot.joint_targets(names, positions)

    def _step_joints(self, targets: dict[str, float]) -> StepResult:
        self.robot.drive_joints(targets)
        substeps = self.settle()
        self.robot.target = self.grasp_point()  # what a later shift or the task's script starts from
        return self._end_step(substeps)

    def _end_step(self, substeps: int) -> StepResult:
        outcome, reason = self.task.check_end()
        reward = self.task.reward(outcome)
        return StepResult(0, reward, outcome != "running", False, outcome, reason, {"substeps": substeps})

    def _pose_goal(self) -> None:
        """Arm at the goal (the grasp point on X_goal); for goal images only (state is restored)."""
        goal = self.goal_position()
        held = self.task.holds_goal_block
        if held:
            bpos, born = self.client.getBasePositionAndOrientation(self.blocks[self.goal_block])
            offset = np.array(bpos) - self.grasp_point()
        self.place_arm(goal, *self.task.goal_pose())
        if held:  # place_arm has touched, so grasp_point() is the posed one
            self.client.resetBasePositionAndOrientation(self.blocks[self.goal_block], self.grasp_point() + offset, born)
            self.touch()
