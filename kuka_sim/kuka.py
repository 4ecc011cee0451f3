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
from kuka_sim.bullet import pb, pybullet_data
from kuka_sim.cameras import KUKA_CAMERAS, Backdrop, hide
from kuka_sim.cell import CellBase, InvalidCommand, StepResult
from kuka_sim.frames import Frame
from kuka_sim.kinematics import (
    ARM_JOINTS,
    BASE_POS,
    COMMANDED_JOINTS,
    FINGERS,
    HOME,
    JOINT_INDICES,
    JOINT_LIMIT,
    JOINT_NAMES,
    TIPS,
    YAW_JOINT,
    grasp_point_of,
    inverse_kinematics,
)
from kuka_sim.lowpoly import lowpoly_sdf
from kuka_sim.reward import block_configs, displacement, hand_crafted_reward

BLOCK = 0.05
TABLE_POS = (0.5, 0.0, -0.626)
FLOOR_Z = -0.626  # the floor the table stands on
WORKSPACE = np.array([[0.3, -0.35, 0.02], [0.75, 0.35, 0.55]])
GOAL_REGION = np.array([[0.45, -0.15], [0.65, 0.15]])
PICK_START = np.array([0.45, 0.0, 0.35])
REACH_FIXED_GOAL = np.array([0.55, 0.0, 0.3])
REACH_REGION = np.array([[0.45, -0.15, 0.2], [0.65, 0.15, 0.4]])
REACH_TOWER_CLEARANCE = 0.1  # x-y distance between the reach goal and the tower, metres
PLACE_ABSOLUTE_START = np.array([0.45, 0.0, 0.55])
LIFT = 0.1
FINGER_OPEN = 0.3
BLUE = (0.1, 0.3, 0.9, 1.0)
RED = (0.9, 0.1, 0.1, 1.0)
GREY = (0.75, 0.7, 0.6, 1.0)
SIDES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
SIDE_NAMES = ("+x", "-x", "+y", "-y")  # of SIDES: where a Pick tower stands, seen from the goal block (world axes)


def _load_table(c) -> int:
    return c.loadURDF(os.path.join(pybullet_data.getDataPath(), "table/table.urdf"), TABLE_POS, useFixedBase=True)


# the table alone, as the cameras see it: the Kuka cell draws it from here (kuka_sim.cameras.Backdrop)
_TABLE = Backdrop(_load_table)


class KukaCell(CellBase):
    """The Kuka block cell. See the module docstring for the world, tasks and end conditions."""

    world = "kuka"
    cameras = KUKA_CAMERAS
    action_size = 4

    def __init__(self, config=None):
        super().__init__(config)
        self._data = pybullet_data.getDataPath()
        self.arm = -1
        self.blocks: list[int] = []
        self.goal_block = -1  # index into self.blocks
        self.tower: list[int] = []  # indices of tower blocks (the blocks whose disturbance counts)
        self.grasp_cid = -1
        self.target = PICK_START.copy()
        self.target_yaw = 0.0
        self.finger = FINGER_OPEN
        self.toppled = False
        self.reach_goal = REACH_FIXED_GOAL.copy()
        self.tower_sides: tuple[str, ...] = ()  # Pick: the side(s) of the goal block its tower(s) stand on
        self._static = None  # (render_mesh, saveState id) of the loaded table, floor and arm; see _clear_world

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
        self._detach()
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
        if self.config.render_mesh == "lowpoly":

            sdf = str(lowpoly_sdf(self._data))
        else:
            sdf = os.path.join(self._data, "kuka_iiwa/kuka_with_gripper2.sdf")
        self.arm = c.loadSDF(sdf)[0]
        c.resetBasePositionAndOrientation(self.arm, BASE_POS, (0, 0, 0, 1))
        self._static = (self.config.render_mesh, c.saveState()) if self.reuse_static_world else None

    def _build_episode(self) -> None:
        if self._static is None:
            self._build_static()
        self.blocks, self.tower, self.goal_block, self.grasp_cid = [], [], -1, -1
        self.tower_sides = ()
        self.toppled = False
        cfg = self.config
        centre = self.rng.uniform(GOAL_REGION[0], GOAL_REGION[1])
        layout = {"pick": self._lay_out_pick, "reach": self._lay_out_reach, "place": self._lay_out_place}[cfg.task]
        start, yaw, finger = layout(centre)
        self._set_arm_joints(start, yaw, finger)
        if cfg.task == "place":
            self.goal_block = self._add_block(tuple(self.grasp_point()), RED)
        self._start_distance = float(np.linalg.norm(self.grasp_point() - self.goal_position()))
        if cfg.task == "place":
            self._attach(self.goal_block)
        self.target, self.target_yaw, self.finger = np.array(start, dtype=np.float64), yaw, finger
        self._drive()
        self._settle(min_steps=10)
        self.sim_time = 0.0
        pos, quat = self.block_poses()
        self._pos0, self._cfg0 = pos.copy(), block_configs(pos, quat)
        self._grip_z0 = float(self.grasp_point()[2])

    def _stack_tower(self, xy) -> None:
        for level in range(self.config.tower_height):
            self.tower.append(self._add_block((xy[0], xy[1], BLOCK / 2 + level * BLOCK), GREY))

    def _lay_out_pick(self, centre):
        """The goal block at ``centre``, a tower beside it on one random side (``row``: two opposite sides);
        (arm start, yaw, finger opening)."""
        cfg, rng = self.config, self.rng
        self.goal_block = self._add_block((centre[0], centre[1], BLOCK / 2), BLUE)
        picked = [int(rng.integers(4))] if cfg.layout == "tower" else list((0, 1) if rng.integers(2) == 0 else (2, 3))
        self.tower_sides = tuple(SIDE_NAMES[k] for k in picked)
        for side in SIDES[picked]:
            self._stack_tower(centre + side * (BLOCK + cfg.tower_gap))
        return PICK_START, 0.0, FINGER_OPEN

    def _lay_out_reach(self, centre):
        """A goal pose (fixed, or drawn in the reach region), a tower clear of it, the start r blocks away."""
        cfg, rng = self.config, self.rng
        self.reach_goal = REACH_FIXED_GOAL.copy() if cfg.goal == "fixed" else rng.uniform(REACH_REGION[0], REACH_REGION[1])
        for _ in range(1000):  # the tower stands clear of the goal
            if np.linalg.norm(centre - self.reach_goal[:2]) >= REACH_TOWER_CLEARANCE:
                break
            centre = rng.uniform(GOAL_REGION[0], GOAL_REGION[1])
        self._stack_tower(centre)
        r = cfg.reach_distance if cfg.reach_distance > 0 else rng.uniform(1.0, 5.0)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        return np.clip(self.reach_goal + r * BLOCK * direction, WORKSPACE[0], WORKSPACE[1]), 0.0, FINGER_OPEN

    def _lay_out_place(self, centre):
        """A tower at ``centre``; the start fixed (``absolute``) or on the half-sphere above the goal (``relative``)."""
        cfg, rng = self.config, self.rng
        self._stack_tower(centre)
        goal = np.array([centre[0], centre[1], BLOCK / 2 + cfg.tower_height * BLOCK])
        if cfg.layout == "absolute":
            return PLACE_ABSOLUTE_START, 0.0, 0.0
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        elevation = rng.uniform(np.radians(30.0), np.radians(90.0))
        direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                              np.sin(elevation)])
        return np.clip(goal + cfg.relative_radius * direction, WORKSPACE[0], WORKSPACE[1]), 0.0, 0.0

    def _add_block(self, pos, rgba) -> int:
        uid = self.client.loadURDF(os.path.join(self._data, "cube_small.urdf"), pos)
        self.client.changeVisualShape(uid, -1, rgbaColor=rgba)
        self.blocks.append(uid)
        self.touch()
        return len(self.blocks) - 1

    def _ik(self, grasp_target: np.ndarray, yaw_joint: float) -> list[float]:
        return inverse_kinematics(self.client, self.arm, self.config.grasp_point, grasp_target, yaw_joint)

    def _set_arm_joints(self, grasp_target, yaw, finger) -> None:
        """Place the arm at a pose instantly: only at reset (and for goal images), never mid-episode."""
        c = self.client
        for i, qi in zip(ARM_JOINTS, HOME):  # IK from the folded home pose finds the elbow-up branch
            c.resetJointState(self.arm, i, qi)
        for _ in range(4):  # and converges in a few rounds
            q = self._ik(grasp_target, yaw)
            for i, qi in zip(ARM_JOINTS, q):
                c.resetJointState(self.arm, i, qi)
        c.resetJointState(self.arm, YAW_JOINT, yaw)
        c.resetJointState(self.arm, FINGERS[0], -finger)
        c.resetJointState(self.arm, FINGERS[1], finger)
        for tip in TIPS:
            c.resetJointState(self.arm, tip, 0.0)
        self.touch()

    def _drive(self, q: list[float] | None = None) -> None:
        """Send motor targets for self.target / target_yaw / finger (the arm's joints: ``q``, or by inverse
        kinematics of the target)."""
        c, arm = self.client, self.arm
        q = self._ik(self.target, self.target_yaw) if q is None else q
        c.setJointMotorControlArray(arm, ARM_JOINTS, pb.POSITION_CONTROL, targetPositions=q,
                                    targetVelocities=[0.0] * 7, forces=[200.0] * 7,
                                    positionGains=[0.3] * 7, velocityGains=[1.0] * 7)
        c.setJointMotorControl2(arm, YAW_JOINT, pb.POSITION_CONTROL, targetPosition=self.target_yaw, force=200.0)
        c.setJointMotorControl2(arm, FINGERS[0], pb.POSITION_CONTROL, targetPosition=-self.finger, force=10.0)
        c.setJointMotorControl2(arm, FINGERS[1], pb.POSITION_CONTROL, targetPosition=self.finger, force=10.0)
        for tip in TIPS:
            c.setJointMotorControl2(arm, tip, pb.POSITION_CONTROL, targetPosition=0.0, force=2.0)

    def _settle(self, min_steps: int = 8, max_steps: int | None = None) -> int:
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
            joints = c.getJointStates(self.arm, ARM_JOINTS + (YAW_JOINT,))
            if max(abs(j[1]) for j in joints) > eps:
                continue
            if all(np.linalg.norm(c.getBaseVelocity(b)[0]) <= eps for b in self.blocks):
                break
        return n

    def _attach(self, index: int) -> None:
        c, uid = self.client, self.blocks[index]
        link = c.getLinkState(self.arm, YAW_JOINT, computeForwardKinematics=True)
        lpos, lorn = link[4], link[5]
        bpos, born = c.getBasePositionAndOrientation(uid)
        inv_pos, inv_orn = c.invertTransform(lpos, lorn)
        rel_pos, rel_orn = c.multiplyTransforms(inv_pos, inv_orn, bpos, born)
        for link_index in range(YAW_JOINT, c.getNumJoints(self.arm)):
            c.setCollisionFilterPair(self.arm, uid, link_index, -1, 0)
        self.grasp_cid = c.createConstraint(self.arm, YAW_JOINT, uid, -1, pb.JOINT_FIXED, (0, 0, 0),
                                            rel_pos, (0, 0, 0), rel_orn)
        c.changeConstraint(self.grasp_cid, maxForce=500.0)

    def _detach(self) -> None:
        if self.grasp_cid >= 0:
            self.client.removeConstraint(self.grasp_cid)
            self.grasp_cid = -1

    # -- measuring ----------------------------------------------------------------------
    def grasp_point(self) -> np.ndarray:
        """X_grip, world frame: below the last arm link, or midway between the finger tips (``grasp_point``)."""
        return self.cached("grasp", self._grasp_point).copy()

    def _grasp_point(self) -> np.ndarray:
        return grasp_point_of(self.client, self.arm, self.config.grasp_point)

    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Grasp point, gripper orientation quaternion (xyzw) and yaw."""
        quat, yaw = self.cached("gripper", self._gripper_orientation)
        return self.grasp_point(), quat.copy(), yaw

    def _gripper_orientation(self) -> tuple[np.ndarray, float]:
        link = self.client.getLinkState(self.arm, YAW_JOINT, computeForwardKinematics=True)
        rot = np.array(self.client.getMatrixFromQuaternion(link[5])).reshape(3, 3)
        return np.array(link[5]), float(np.arctan2(rot[1, 0], rot[0, 0]))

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
        return self.arm

    def world_frames(self) -> list[Frame]:
        """``gripper`` (the grasp point, in the gripper's orientation), ``block_<i>`` and ``goal``."""
        grasp, quat, _ = self.gripper_pose()
        pos, quats = self.block_poses()
        return ([Frame("gripper", tuple(map(float, grasp)), tuple(map(float, quat)))]
                + [Frame(f"block_{i}", tuple(map(float, p)), tuple(map(float, q))) for i, (p, q) in enumerate(zip(pos, quats))]
                + super().world_frames())

    def goal_position(self) -> np.ndarray:
        if self.config.task == "reach":
            return self.reach_goal.copy()
        pos, _ = self.block_poses()
        if self.config.task == "pick":
            return pos[self.goal_block].copy()
        top = pos[self.tower[-1]]
        return np.array([top[0], top[1], top[2] + BLOCK])

    def joint_state(self):
        return self.cached("joint_state", self._read_joint_state)

    def _read_joint_state(self):
        states = self.client.getJointStates(self.arm, JOINT_INDICES)
        return list(JOINT_NAMES), np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def features(self, space: str | None = None) -> np.ndarray:
        space = space or self.config.observation_space
        if space == "images":
            raise ValueError("the images space has no feature vector; use images()")
        grip, quat, yaw = self.gripper_pose()
        pos, bquat = self.block_poses()
        sensed = np.delete(pos, self.goal_block, axis=0) if self.config.task == "place" else pos
        cfg = self.config
        return feat.build_observation(space, self.goal_position(), grip, quat, yaw, pos, bquat, sensed,
                                      cfg.sens_meridians, cfg.sens_parallels, cfg.sens_r_max_blocks * BLOCK)

    def tower_displacement(self) -> float:
        pos, _ = self.block_poses()
        return displacement(pos[self.tower], self._pos0[self.tower])

    def _reward(self, outcome: str) -> float:
        if self.config.task == "reach":  # eq. 4.1
            return -float(np.linalg.norm(self.grasp_point() - self.reach_goal))
        pos, quat = self.block_poses()
        cfg = block_configs(pos, quat)
        return hand_crafted_reward(self.goal_position(), self.grasp_point(), cfg[self.tower], self._cfg0[self.tower],
                                   self.config.lam, outcome, self.config.chi)

    def _info(self) -> dict:
        pos, _ = self.block_poses()
        moved = np.linalg.norm(pos[self.tower] - self._pos0[self.tower], axis=1) if self.tower else np.zeros(0)
        self.toppled = self.toppled or bool(np.any(moved > BLOCK / 2))
        return {
            "seed": self.seed,
            "step": self.step_index,
            "goal": self.goal_position(),
            "grasp_point": self.grasp_point(),
            "grasped": self.grasp_cid >= 0,
            "block_displacement": float(moved.sum()),
            "toppled": self.toppled,
            "n_blocks": len(self.blocks),
            "distance": float(np.linalg.norm(self.grasp_point() - self.goal_position())),
            "start_distance": getattr(self, "_start_distance", float("nan")),
        } | ({"at_goal": bool(np.linalg.norm(self.grasp_point() - self.reach_goal) <= self.config.reach_tolerance)}
             if self.config.task == "reach" else {})

    # -- stepping -------------------------------------------------------------------------
    def _move(self, target: np.ndarray, yaw: float | None = None) -> int:
        self.target = np.clip(target, WORKSPACE[0], WORKSPACE[1])
        if yaw is not None:
            self.target_yaw = float(yaw)
        self._drive()
        return self._settle()

    def _step(self, action: np.ndarray) -> StepResult:
        grip, _, _ = self.gripper_pose()
        joint_yaw = self.client.getJointState(self.arm, YAW_JOINT)[0]
        with np.errstate(over="ignore", invalid="ignore"):
            target = grip + action[:3]
            dyaw = float(np.mod(action[3] + np.pi, 2.0 * np.pi) - np.pi)
            yaw = joint_yaw - dyaw  # the joint axis points down: +dyaw about world z is -dyaw about it
        return self._end_step(self._move(target, yaw))

    def joint_targets(self, names: list[str], positions) -> dict[str, float]:
        """The arm's joints (``J0``..``J6``, within their limits) and the gripper's yaw joint (continuous) may be
        commanded; the fingers belong to the task's scripts."""
        try:
            values = np.asarray(positions, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidCommand(f"joint positions are not numbers: {exc}") from None
        if len(names) != values.size or not names:
            raise InvalidCommand(f"{len(names)} joint names for {values.size} positions")
        unknown = [n for n in names if n not in COMMANDED_JOINTS]
        if unknown or len(set(names)) != len(names):
            raise InvalidCommand(f"joints {unknown or names} are not the arm's {', '.join(COMMANDED_JOINTS)} (each "
                                 "once)")
        if not np.all(np.isfinite(values)):
            raise InvalidCommand(f"non-finite joint positions {values.tolist()}; nothing was changed")
        for name, v in zip(names, values):
            i = COMMANDED_JOINTS.index(name)
            if i < len(ARM_JOINTS) and abs(v) > JOINT_LIMIT[i] + 1e-9:
                raise InvalidCommand(f"joint {name} position {v:.4f} is past its limit +-{JOINT_LIMIT[i]:.4f} rad")
        return dict(zip(names, map(float, values)))

    def _step_joints(self, targets: dict[str, float]) -> StepResult:
        c = self.client
        now = [s[0] for s in c.getJointStates(self.arm, ARM_JOINTS)]
        q = [targets.get(JOINT_NAMES[i], now[i]) for i in ARM_JOINTS]
        self.target_yaw = targets.get(JOINT_NAMES[YAW_JOINT], self.target_yaw)
        self._drive(q)
        substeps = self._settle()
        self.target = self.grasp_point()  # what a later shift or the task's script starts from
        return self._end_step(substeps)

    def _end_step(self, substeps: int) -> StepResult:
        outcome, reason = self._check_end()
        reward = self._reward(outcome)
        status = {"running": "running", "success": "success", "failure": "failure"}[outcome]
        return StepResult(0, reward, outcome != "running", False, status, reason, {"substeps": substeps})

    def _check_end(self) -> tuple[str, str]:
        pos, _ = self.block_poses()
        grip = self.grasp_point()
        if self.config.task == "reach":
            dist = float(np.linalg.norm(grip - self.reach_goal))
            if dist <= self.config.reach_tolerance and self.config.reach_terminate:
                return "success", f"grasp point {dist:.3f} m from the goal"
            return "running", ""
        if self.config.task == "pick":
            goal = pos[self.goal_block]
            if np.linalg.norm(grip - goal) <= self.config.grasp_tolerance:
                return self._scripted_pick()
            moved = np.linalg.norm(goal[:2] - self._pos0[self.goal_block][:2])
            if moved > BLOCK or goal[2] < 0.0:
                return "failure", f"goal block pushed {moved:.3f} m from its start"
            return "running", ""
        if np.any(np.linalg.norm(pos[self.tower] - self._pos0[self.tower], axis=1) > BLOCK / 2):
            return "failure", "tower toppled"
        if np.linalg.norm(pos[self.goal_block] - self.goal_position()) <= self.config.place_tolerance:
            return self._scripted_place()
        return "running", ""

    def _scripted_pick(self) -> tuple[str, str]:
        z0 = self.block_poses()[0][self.goal_block][2]
        self.finger = 0.0
        self._drive()
        self._settle(min_steps=40, max_steps=120)
        self._attach(self.goal_block)
        self._move(self.grasp_point() + (0.0, 0.0, LIFT))
        rise = self.block_poses()[0][self.goal_block][2] - z0
        if rise >= LIFT / 2:
            return "success", f"goal block grasped and lifted {rise:.3f} m"
        return "failure", f"grasp closed but the block rose only {rise:.3f} m"

    def _scripted_place(self) -> tuple[str, str]:
        goal = self.goal_position()
        self.finger = FINGER_OPEN
        self._drive()
        self._settle(min_steps=20, max_steps=60)
        self._detach()
        self._settle(min_steps=20)
        self._move(self.grasp_point() + (0.0, 0.0, LIFT))
        pos, _ = self.block_poses()
        off = np.linalg.norm(pos[self.goal_block] - goal)
        if np.any(np.linalg.norm(pos[self.tower] - self._pos0[self.tower], axis=1) > BLOCK / 2):
            return "failure", "tower toppled on release"
        if off > BLOCK / 2:
            return "failure", f"released block ended {off:.3f} m from the goal"
        return "success", f"block placed {off:.3f} m from the goal"

    def _pose_goal(self) -> None:
        """Arm at the goal (the grasp point on X_goal); for goal images only (state is restored)."""
        goal = self.goal_position()
        held = self.config.task == "place"
        if held:
            bpos, born = self.client.getBasePositionAndOrientation(self.blocks[self.goal_block])
            offset = np.array(bpos) - self.grasp_point()
        yaw = 0.0 if self.config.task == "reach" else self.target_yaw  # reach: the goal pose has the start's yaw
        self._set_arm_joints(goal, yaw, 0.0 if held else FINGER_OPEN)
        if held:  # _set_arm_joints has touched, so grasp_point() is the posed one
            self.client.resetBasePositionAndOrientation(self.blocks[self.goal_block], self.grasp_point() + offset, born)
            self.touch()
