"""Shared parts of the simulated worlds: the PyBullet client, step results, command checks.

Every world lives in its own ``BulletClient`` in DIRECT mode (never the global ``pybullet``
module), so several cells can share one process. One ``numpy.random.Generator`` per
episode, seeded by ``reset(seed)``, drives every random draw; each reset starts from the
same physics state (an empty world here; the Kuka cell keeps its table and arm loaded and
removes the blocks, see ``KukaCell._clear_world``), so the same seed gives the same
trajectory and the same image bytes, whatever ran before.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cell_base.images import stack_channels
from kuka_sim.bullet import bullet_client, direct_client, pb, pybullet_data
from kuka_sim.cameras import Backdrop, Camera, render
from kuka_sim.config import CellConfig
from kuka_sim.frames import Frame, body_urdf, link_frames

PHYSICS_DT = 1.0 / 240.0


class InvalidCommand(ValueError):
    """A command that was refused and changed nothing (non-finite, wrong size, ...)."""


def check_shift(shift, size: int) -> np.ndarray:
    """The shift as a float64 vector of ``size``, or InvalidCommand naming what is wrong."""
    try:
        arr = np.asarray(shift, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidCommand(f"shift is not a numeric vector: {exc}") from None
    if arr.shape != (size,):
        raise InvalidCommand(f"shift must have {size} components, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InvalidCommand(f"shift has non-finite components {arr.tolist()}; nothing was changed")
    return arr


@dataclass
class StepResult:
    """What one step (or a reset) returns besides the observation."""

    step: int
    reward: float
    terminated: bool
    truncated: bool
    status: str  # "running" | "success" | "failure" | "truncated"
    reason: str
    info: dict = field(default_factory=dict)


def new_client() -> bullet_client.BulletClient:
    client = direct_client()
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    return client


class CellBase:
    """Common machinery; subclasses build the world and define step semantics."""

    cameras: tuple[Camera, ...] = ()
    action_size: int = 0

    def __init__(self, config: CellConfig | None = None):
        self.config = config or CellConfig()
        self.client = new_client()
        self.rng = np.random.default_rng(0)
        self.seed: int = 0
        self.step_index = 0  # index of the current observation (1 after reset)
        self.sim_time = 0.0
        self.done = False
        self.last: StepResult | None = None
        self._images: dict[str, np.ndarray] = {}  # camera name -> image of the current state (see image())
        self._goal_images: dict[str, np.ndarray] | None = None
        self._cache: dict = {}  # measurements of the current physics state; see touch()

    def touch(self) -> None:
        """Forget cached measurements and images: call after anything moves bodies (simulation, resets, restores)."""
        self._cache.clear()
        self._images = {}

    def cached(self, key: str, compute):
        """``compute()`` once per physics state (results are shared: callers must not modify them)."""
        try:
            return self._cache[key]
        except KeyError:
            value = self._cache[key] = compute()
            return value

    # -- frames for ROS tools (kuka_sim.frames) ------------------------------------
    def robot_body(self) -> int:
        """The PyBullet body of the robot (the arm)."""
        raise NotImplementedError

    def frames(self) -> list[Frame]:
        """Every moving frame of the cell in the world frame: the robot's links, then the world's own
        (:meth:`world_frames`)."""
        return self.robot_frames() + self.world_frames()

    def robot_frames(self) -> list[Frame]:
        """The robot's links in the world frame (what a real arm's robot_state_publisher gives from its joints)."""
        return self.cached("robot_frames", lambda: link_frames(self.client, self.robot_body()))

    def world_frames(self) -> list[Frame]:
        """The frames besides the robot's links: ``goal`` (and the subclass's own)."""
        return [Frame("goal", tuple(map(float, self.goal_position())))]

    def robot_urdf(self) -> str:
        """The URDF of the robot as loaded (its link frames are those of :meth:`frames`)."""
        return body_urdf(self.client, self.robot_body())

    # -- lifecycle -----------------------------------------------------------------
    def close(self) -> None:
        if self.client is not None:
            try:
                self.client.disconnect()
            except pb.error:
                pass
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def reset(self, seed: int | None = None, **overrides) -> StepResult:
        """Start a new episode. ``overrides`` replace config fields (validated first)."""
        config = self.config.replace(**overrides) if overrides else self.config
        if config.world != self.world:
            raise ValueError(f"this cell simulates {self.world!r}; build a new cell for {config.world!r}")
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
        if not 0 <= int(seed) < 2**63:
            raise ValueError(f"seed must be in [0, 2**63), got {seed}")
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._clear_world()
        self.step_index = 1
        self.sim_time = 0.0
        self.done = False
        self.touch()
        self._goal_images = None
        self._build_episode()
        self.touch()
        self.last = StepResult(1, 0.0, False, False, "running", "", self._info())
        return self.last

    def step(self, shift) -> StepResult:
        """Apply one shift, simulate until settled, return the result of the new observation."""
        self._check_running()
        action = check_shift(shift, self.action_size)
        return self._advance(lambda: self._step(action))

    def step_joints(self, names, positions) -> StepResult:
        """One step toward joint positions instead of a shift (what a joint trajectory controller is given): the
        named joints' motors take ``positions``, the others keep their targets; then as :meth:`step`. Raises
        InvalidCommand (nothing changed) on an unknown joint, a non-finite position or one past a joint's limit."""
        self._check_running()
        targets = self.joint_targets(list(names), positions)
        return self._advance(lambda: self._step_joints(targets))

    def joint_targets(self, names: list[str], positions) -> dict[str, float]:
        """``{name: position}`` of a joint command, checked; InvalidCommand names what is wrong."""
        raise InvalidCommand(f"the {self.world} world takes no joint positions")

    def _step_joints(self, targets: dict[str, float]) -> StepResult:
        raise NotImplementedError

    def _check_running(self) -> None:
        if self.client is None:
            raise RuntimeError("cell is closed")
        if self.step_index == 0:
            raise RuntimeError("call reset() before step()")

    def _advance(self, simulate) -> StepResult:
        if self.done:
            raise RuntimeError("episode is over; call reset()")
        self.touch()
        result = simulate()
        self.step_index += 1
        result.step = self.step_index
        if not (result.terminated or result.truncated) and self.step_index >= self.config.max_steps:
            result = self._truncate(result)
        self.done = result.terminated or result.truncated
        result.info = {**self._info(), **result.info}
        self.last = result
        return result

    def _simulate(self, n: int) -> None:
        for _ in range(n):
            self.client.stepSimulation()
        self.sim_time += n * PHYSICS_DT
        self.touch()

    # -- images --------------------------------------------------------------------
    def image(self, name: str) -> np.ndarray:
        """RGB uint8 (H, W, 3) of camera ``name`` at the current step, rendered once per step on demand."""
        try:
            return self._images[name]
        except KeyError:
            pass
        cams = {c.name: c for c in self.cameras}
        if name not in cams:
            raise KeyError(f"no camera {name!r} in the {self.world} world (cameras: {', '.join(cams)})")
        img = self._images[name] = self.render_camera(cams[name])
        return img

    static_backdrop = True
    """Draw the world's static bodies from a backdrop rendered once per camera (``kuka_sim.cameras.Backdrop``):
    the same image bytes (but for a rare pixel at a tie in depth, see there) without rasterising them on every
    frame. False (read when the world loads its bodies)
    rasterises everything on every frame, as the render did before the backdrop (``bench/sim_speed.py``'s
    baseline the render speed is measured against: ``render_mesh="full"`` and False)."""

    _backdrop_on = False  # set by the world once it has hidden its static bodies from its own cameras

    def backdrop(self) -> Backdrop | None:
        """This world's backdrop (None: it has none)."""
        return None

    def render_camera(self, camera: Camera) -> np.ndarray:
        """Render ``camera`` now at the configured image size."""
        if self._backdrop_on:
            return self.backdrop().render(self.client, camera, self.config.image_size)
        return render(self.client, camera, self.config.image_size)

    def images(self) -> dict[str, np.ndarray]:
        """Camera name -> RGB uint8 (H, W, 3) of the current step, each rendered once per step on demand."""
        return {c.name: self.image(c.name) for c in self.cameras}

    def goal_images(self) -> dict[str, np.ndarray]:
        """Camera name -> RGB uint8 image of the goal configuration, without disturbing the episode."""
        if self._goal_images is None:
            images = self._images  # the episode's own images stay valid: its state is restored below
            state = self.client.saveState()
            try:
                self._pose_goal()
                self.touch()
                self._goal_images = {c.name: self.render_camera(c) for c in self.cameras}
            finally:
                self.client.restoreState(state)
                self.client.removeState(state)
                self.touch()
                self._images = images
        return self._goal_images

    def stacked_images(self, goal: bool = False) -> np.ndarray:
        """All cameras stacked by colour channel, (H, W, 3 * n_cameras) uint8 (128x128x6 for Kuka)."""
        imgs = self.goal_images() if goal else self.images()
        return stack_channels([imgs[c.name] for c in self.cameras])

    # -- subclass hooks ---------------------------------------------------------------
    world = ""

    def _clear_world(self) -> None:
        """An empty physics world with the cell's physics settings (before ``_build_episode``)."""
        self._backdrop_on = False
        self.client.resetSimulation()
        self.client.setGravity(0, 0, -9.81)
        self.client.setTimeStep(PHYSICS_DT)
        self.client.setPhysicsEngineParameter(deterministicOverlappingPairs=1)

    def _build_episode(self) -> None:
        raise NotImplementedError

    def _step(self, action: np.ndarray) -> StepResult:
        raise NotImplementedError

    def _truncate(self, result: StepResult) -> StepResult:
        result.truncated = True
        result.status = "truncated"
        result.reason = f"max_steps={self.config.max_steps} reached"
        return result

    def _pose_goal(self) -> None:
        raise NotImplementedError

    def _info(self) -> dict:
        return {}

    def features(self) -> np.ndarray:
        raise NotImplementedError

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        raise NotImplementedError
