"""Configuration of the simulated cell: one dataclass, a docstring per field (CleanRL style), each limit declared
once in the field's type. The validation (pydantic), sim_node's ROS parameter descriptors
(``cell_base.params.config_specs``) and the agent's training settings (``rl_agent.config``, which
reuses these types) all come from here."""
from __future__ import annotations

from dataclasses import asdict, replace
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, StrictBool
from pydantic.dataclasses import dataclass

from cell_base.params import SETTINGS, one_line_errors, settings
from kuka_sim.features import SPACES

World = Literal["kuka", "reacher"]
Task = Literal["pick", "place", "reach"]
Layout = Literal["tower", "row", "absolute", "relative", "free"]
ObservationSpace = Literal["all", "none", "sens", "sens_no_gr", "images"]
GraspPoint = Literal["link", "fingers"]  # where X_grip is: CellConfig.grasp_point
Goal = Literal["random", "fixed"]
Chi = Literal["pose", "position"]  # what eq. 3.8's chi of a block is: CellConfig.chi
ReacherBounds = Literal["open", "thesis"]  # the Reacher's joint limits: CellConfig.reacher_bounds
ReacherStart = Literal["clear", "across_stop"]  # which side of the goal a Reacher start lies: CellConfig.reacher_start
Degrees = Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)]
TOWER_GAP_MAX = 0.2
"""Metres: CellConfig.tower_gap is in [0, TOWER_GAP_MAX]."""
TowerHeight = Annotated[int, Field(ge=1, le=9)]
"""Blocks in a tower: 1..9, the thesis's range (Tables 3.2-3.4)."""
TowerGap = Annotated[float, Field(ge=0.0, le=TOWER_GAP_MAX, allow_inf_nan=False)]
Lam = Annotated[float, Field(ge=0.0, le=1e6, allow_inf_nan=False)]
"""Lambda of eq. 3.8: finite, >= 0."""
MaxSteps = Annotated[int, Field(ge=1, le=10_000_000)]
Positive = Annotated[float, Field(gt=0.0, le=1e6, allow_inf_nan=False)]
"""A tolerance, radius or speed: finite and > 0."""

OBS_SPACES = SPACES + ("images",)
GRASP_POINTS: tuple[str, ...] = GraspPoint.__args__


@dataclass(frozen=True)
class WorldRules:
    """What the code outside a world's cell class needs to know of that world: each such rule is stated once,
    here, and read from :data:`WORLD_RULES` (not by comparing world names)."""

    tasks: tuple[str, ...]
    """Its tasks."""
    spaces: tuple[str, ...]
    """Its observation spaces."""
    reach_distance_max: float
    """Reach tasks: the largest start distance (CellConfig.reach_distance), in ``reach_distance_unit``."""
    reach_distance_unit: str
    cameras: int
    """How many cameras its cell renders (three image channels each; the cell classes' ``cameras``)."""
    grasp_point: bool = False
    """Its arm has a grasp point and a yaw (Kuka): CellConfig.grasp_point applies, ``cell_state`` reports them,
    and the first five numbers of a state are the arm's."""
    joint_bounds: bool = False
    """CellConfig.reacher_bounds applies (the Reacher's joint limits)."""


WORLD_RULES: dict[str, WorldRules] = {
    "kuka": WorldRules(tasks=("pick", "place", "reach"), spaces=OBS_SPACES, reach_distance_max=10.0,
                       reach_distance_unit="blocks", cameras=2, grasp_point=True),
    "reacher": WorldRules(tasks=("reach",), spaces=("images", "none"), reach_distance_max=180.0,
                          reach_distance_unit="degrees", cameras=1, joint_bounds=True),
}
"""The rules of each world (CellConfig.world)."""


@dataclass(frozen=True)
class TaskRules:
    """What the code outside a task's class (``kuka_sim.tasks``) needs to know of that task: each such rule is
    stated once, here, and read from :data:`TASK_RULES` (not by comparing task names)."""

    layouts: tuple[str, ...]
    """Its layouts (CellConfig.layout); the first is CellConfig's default."""
    headline_layout: str
    """The layout of the thesis's headline cell of the task (Pick: Table 3.4's tower; Place: Table 3.2's
    relative start): training's default layout, the scripted baseline's and the demo's."""
    headline_height: int = 0
    """The tower height of that cell (Pick 3, Place 4); 0: the task has no tower of its own (Reach)."""
    holds_goal_block: bool = False
    """The arm starts holding the goal block and carries it to the goal (Place): the sensing sphere does not
    see it, and a scripted approach moves the block, not the grasp point."""
    goal_images: bool = False
    """Its goal is a pose given as images (Reach, sections 4.4.1-4.4.2): success is the grasp point (fingertip)
    at the goal (``info["at_goal"]``), and a run is named by its goal and reward."""
    tower_gap: bool = False
    """Its towers stand CellConfig.tower_gap from the goal block (Pick); a gap other than the thesis's is named
    in a row."""
    policy_per_layout: bool = False
    """Its policies are trained and named per layout (Place: absolute or relative, Table 3.2); Pick's train on
    a tower and are tested on rows."""


TASK_RULES: dict[str, TaskRules] = {
    "pick": TaskRules(layouts=("tower", "row"), headline_layout="tower", headline_height=3, tower_gap=True),
    "place": TaskRules(layouts=("absolute", "relative"), headline_layout="relative", headline_height=4,
                       holds_goal_block=True, policy_per_layout=True),
    "reach": TaskRules(layouts=("free",), headline_layout="free", goal_images=True),
}
"""The rules of each task (CellConfig.task)."""

WORLDS: tuple[str, ...] = World.__args__
TASKS = {world: rules.tasks for world, rules in WORLD_RULES.items()}
"""The tasks of each world."""
LAYOUTS = {task: rules.layouts for task, rules in TASK_RULES.items()}
"""The layouts of each task; the first is the default."""
ROW = "row"
"""Pick's row layout: the goal block between two towers of ``tower_height`` on opposite sides. At height 1 it is
the thesis's row (section 3.5: one block on each opposite side), the test its Table 3.4 calls ``pick 3 on
row``."""
WORLD_SPACES = {world: rules.spaces for world, rules in WORLD_RULES.items()}
"""The observation spaces of each world."""
REACH_DISTANCE_MAX = {world: rules.reach_distance_max for world, rules in WORLD_RULES.items()}
"""Reach tasks: the largest start distance of each world (Kuka blocks, Reacher degrees)."""


@one_line_errors
@dataclass(frozen=True, config=SETTINGS)
class CellConfig:
    """The settings of one cell (world, task, episode, cameras, sensing sphere, reward); invalid ones raise
    ``pydantic.ValidationError`` (a ValueError) naming the field."""

    world: World = "kuka"
    """Which world: ``kuka`` (Chapter 3 block cell) or ``reacher`` (section 4.4.2)."""
    task: Task = "pick"
    """Kuka: ``pick``, ``place`` or ``reach`` (a goal pose given as images, section 4.4.1); Reacher: ``reach``."""
    layout: Layout = "tower"
    """Pick: ``tower`` (tower on one random side) or ``row`` (towers on two opposite sides; at ``tower_height`` 1
    the thesis's row, one block on each side);
    Place: ``absolute`` (fixed arm start) or ``relative`` (start on a half-sphere above the tower)."""
    tower_height: TowerHeight = 3
    """Blocks in the tower, 1..9 (each row tower too; Kuka reach: the tower standing beside the goal)."""
    tower_gap: TowerGap = 0.004
    """Pick: the gap between the goal block and each tower, metres, 0..0.2. The default 4 mm is the thesis's
    "adjacent" tower (Figure 3.3). The open hand is far wider than that: coming down with the fingers across a
    diagonal, a finger base lands on the tower and topples it before the fingers close, so with 4 mm the
    displacement measures the yaw of the descent as much as the path; at 3 cm the diagonal hand mostly passes
    beside the tower (test/kuka_sim/test_cell.py)."""
    observation_space: ObservationSpace = "sens"
    """``all``, ``none``, ``sens``, ``sens_no_gr`` (feature vectors) or ``images`` (cameras)."""
    image_size: Annotated[int, Field(ge=16, le=1024)] = 128
    """Width and height of every camera image, pixels."""
    render_mesh: Literal["lowpoly", "full"] = "lowpoly"
    """Kuka arm visual meshes for the cameras: ``lowpoly`` (decimated to 5% of the triangles, kuka_sim.lowpoly;
    the two cameras render about 2.5x as fast, bench/render_views.py) or ``full`` (pybullet_data's originals).
    Physics is the same for both."""
    sens_meridians: Annotated[int, Field(ge=1, le=256)] = 16
    """Sensing sphere: number of meridians a (azimuth sectors)."""
    sens_parallels: Annotated[int, Field(ge=1, le=256)] = 8
    """Sensing sphere: number of parallels o (polar sectors)."""
    sens_r_max_blocks: Positive = 40.0
    """Sensing radius r_max in block sizes (40 * 0.05 m = 2 m)."""
    lam: Lam = 0.0
    """Lambda of eq. 3.8: weight of the block-disturbance penalty."""
    chi: Chi = "position"
    """What eq. 3.8's chi_i, a block's configuration, is: ``pose`` (x, y, z and orientation quaternion q, in R^7: the
    thesis's own definition, eq. 3.2) or ``position`` (the centre only: this project's deviation and its default,
    chosen from two seeds at 40,960 env steps and lambda = 1/36, where every ``pose`` episode timed out; kuka_sim.reward
    says how). A tipped block weighs far more in ``pose``."""
    max_steps: MaxSteps = 50
    """Observations per episode before it is truncated."""
    relative_radius: Positive = 0.15
    """Place/relative: radius r of the start half-sphere around the goal, metres."""
    grasp_point: GraspPoint = "fingers"
    """Kuka: where X_grip is. ``fingers`` (the default): midway between the two finger
    tips in x-y, at the height below, where a grasped block sits (kuka_sim.kuka). ``link``: 0.25 m below the
    last arm link's origin, the point this project used first; it lies 2.4 cm off the centre of the fingers,
    toward the gripper's own +y (world +y at yaw 0), so the fingers reach 2.4 cm further to one side than the
    grasp point says. A policy's card records the point it was trained with (cards that predate this
    setting mean ``link``), and its evaluation, demo and agent_node use the same."""
    grasp_tolerance: Positive = 0.02
    """Pick: the scripted grasp closes when the grasp point is this close to the goal block centre, metres."""
    place_tolerance: Positive = 0.015
    """Place: the scripted release opens when the held block is this close to the goal, metres."""
    substeps_max: Annotated[int, Field(ge=10, le=10000)] = 240
    """Cap on physics substeps (1/240 s each) per step while waiting for the arm to settle."""
    settle_velocity: Positive = 0.01
    """The arm (rad/s) and blocks (m/s) count as settled below this speed."""
    reacher_success_tolerance: Positive = 0.02
    """Reacher: the episode succeeds when the fingertip is this close to the goal fingertip, metres."""
    goal: Goal = "random"
    """Reach tasks: ``random`` (a new goal every episode) or ``fixed`` (one goal for every episode, as the
    thesis's policies that see only z_t need: Kuka the grasp point at (0.55, 0, 0.3), Reacher the joints at
    (0, 1) rad; the blocks still vary)."""
    reach_distance: Annotated[float, Field(ge=0.0, le=REACH_DISTANCE_MAX["reacher"])] = 0.0
    """Reach tasks: how far the start is from the goal (Table 4.2's rows). Kuka: r in blocks (0.05 m), the start
    grasp point is the goal's plus r blocks along a random direction (clipped to the workspace); 0 draws r
    uniformly from [1, 5]. Reacher: the bottom joint's difference in degrees (the elbow as the goal, the sign at
    random); 0 gives a start drawn independently of the goal."""
    reach_tolerance: Positive = 0.025
    """Kuka reach: success when the grasp point is this close to the goal's, metres (half a block)."""
    reach_terminate: StrictBool = True
    """Reach tasks: end the episode when the state says the goal is reached. ``false`` runs every episode to
    ``max_steps`` (the visual loop: only images may tell the agent it arrived); ``info["at_goal"]`` then says,
    and the episode counts as a success when its last observation is at the goal."""
    reacher_reward: Literal["shaped", "distance"] = "shaped"
    """Reacher's hand-crafted reward: ``shaped`` (-10 d_tip^2, +50 on success) or ``distance`` (eq. 4.1:
    minus the joint-space distance to the goal, no bonus; the baseline of section 4.5)."""
    reacher_bounds: ReacherBounds = "open"
    """Reacher's joint limits. ``open``: the bottom joint turns without end and the elbow bends to +-3 rad
    (pybullet_data's reacher.xml), so the fingertip can pass within 2 cm of the board's centre. ``thesis``: the
    world of section 4.4.2 and Table 4.2's discussion, "a physical boundary of 180 degrees" and the path
    through the centre of the board illegal: the bottom joint stops at +-180 degrees (it does not wrap, so the
    arm never turns past the back of the board, and the state distance does not wrap either) and the elbow at
    +-90 degrees (the fingertip stays at least 0.149 m from the centre). The pictures are the same."""
    reacher_goal_base: Degrees = 0.0
    """Reacher with ``goal=fixed``: the goal's bottom-joint angle, degrees (the elbow at 1 rad). The thesis does not
    give its goal; 0 puts the bottom joint's stops behind the arm, 160 puts them 20 degrees from the goal."""
    reacher_start: ReacherStart = "clear"
    """Reacher with ``reach_distance`` d > 0: where the start lies. ``clear``: d degrees from the goal on a side
    whose direct path to it is free (with ``thesis`` bounds, the other side where the first passes a stop).
    ``across_stop`` (``thesis`` bounds only): d degrees past the stop nearer the goal, so that the direct path
    of d degrees runs through the stop and the only legal one turns 360 - d degrees the other way (the thesis's
    "physical boundary of 180 degrees" between start and goal); a random goal is then drawn within d degrees of
    a stop, a fixed one must be (|reacher_goal_base| + d > 180)."""

    def __post_init__(self) -> None:
        if problem := combination_problem(self):
            raise ValueError(problem)

    def replace(self, **changes) -> CellConfig:
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)


KUKA = (("world", ("kuka",)),)
HELP_GROUPS = (
    ("the cell", (), ("world", "task", "layout", "tower_height", "observation_space", "max_steps")),
    ("cameras", (), ("image_size", "render_mesh")),
    ("the sensing sphere (sens, sens_no_gr)", KUKA + (("observation_space", ("sens", "sens_no_gr")),),
     ("sens_meridians", "sens_parallels", "sens_r_max_blocks")),
    ("the reward, eq. 3.8 (Pick, Place)", KUKA + (("task", ("pick", "place")),), ("lam", "chi")),
    ("the arm (Kuka)", KUKA, ("grasp_point", "substeps_max", "settle_velocity")),
    ("Pick", KUKA + (("task", ("pick",)),), ("tower_gap", "grasp_tolerance")),
    ("Place", KUKA + (("task", ("place",)),), ("relative_radius", "place_tolerance")),
    ("Reach", (("task", ("reach",)),), ("goal", "reach_distance", "reach_tolerance", "reach_terminate")),
    ("the Reacher", (("world", ("reacher",)), ("task", ("reach",))),
     ("reacher_success_tolerance", "reacher_reward", "reacher_bounds", "reacher_goal_base", "reacher_start")),
)
"""CellConfig's fields by what they are about, for ``--help`` (``cell_base.params.config_specs``): (heading, the
settings under which they matter, field names)."""


def combination_problem(cfg: CellConfig) -> str | None:
    """What is wrong with the fields of ``cfg`` together (each field alone is checked by its type), or None."""
    if cfg.task not in TASKS[cfg.world]:
        return f"task for world {cfg.world!r} must be one of {TASKS[cfg.world]}, got {cfg.task!r}"
    if cfg.layout not in LAYOUTS[cfg.task]:
        return f"layout for task {cfg.task!r} must be one of {LAYOUTS[cfg.task]}, got {cfg.layout!r}"
    if cfg.observation_space not in WORLD_SPACES[cfg.world]:
        return (f"observation_space for world {cfg.world!r} must be one of {WORLD_SPACES[cfg.world]}, "
                f"got {cfg.observation_space!r}")
    if problem := reacher_start_problem(cfg):
        return problem
    if cfg.reach_distance > REACH_DISTANCE_MAX[cfg.world]:
        unit = WORLD_RULES[cfg.world].reach_distance_unit
        return (f"reach_distance for world {cfg.world!r} must be in [0, {REACH_DISTANCE_MAX[cfg.world]:g}] ({unit}), "
                f"got {cfg.reach_distance!r}")
    return None


def reacher_start_problem(cfg: CellConfig) -> str | None:
    """What is wrong with the Reacher's goal and start settings together (``reacher_start=across_stop`` needs a
    start that can pass a stop), or None."""
    if cfg.world != "reacher" and cfg.reacher_goal_base != 0.0:
        return f"reacher_goal_base is the Reacher's, got {cfg.reacher_goal_base!r} for world {cfg.world!r}"
    if cfg.reacher_start == "clear":
        return None
    if cfg.world != "reacher" or cfg.reacher_bounds != "thesis" or cfg.reach_distance <= 0:
        return "reacher_start=across_stop needs world reacher, reacher_bounds thesis and reach_distance > 0"
    if cfg.goal == "fixed" and abs(cfg.reacher_goal_base) + cfg.reach_distance <= 180.0:
        return (f"reacher_start=across_stop: a start {cfg.reach_distance:g} degrees from the goal at "
                f"{cfg.reacher_goal_base:g} cannot pass a stop (|reacher_goal_base| + reach_distance must exceed 180)")
    return None


def reach_success_tolerance(world: str) -> float:
    """The reach tasks' state-space success tolerance of ``world`` in the default config, metres (for clients
    that judge success from ``cell_state``: the grasp point for Kuka, the fingertip for Reacher)."""
    d = CellConfig()
    return d.reach_tolerance if world == "kuka" else d.reacher_success_tolerance


def at_goal(world: str, position, goal) -> bool:
    """Whether a reach task's grasp point (Kuka) or fingertip (Reacher) at ``position`` is within
    :func:`reach_success_tolerance` of ``goal`` (both in metres, world frame)."""
    return float(np.linalg.norm(np.subtract(position, goal))) <= reach_success_tolerance(world)


def episode_success(status: str, at_goal_now: bool | None) -> bool:
    """The task's judgement of an ended episode, the one rule every client reports: it ended in "success", or,
    for a reach task that does not stop at the goal (``reach_terminate`` false), it was truncated at the goal
    (``at_goal_now``: ``info["at_goal"]`` of the last observation, None where the task has no goal to reach)."""
    return status == "success" or (status == "truncated" and bool(at_goal_now))


CONFIG_FIELDS = settings(CellConfig)
