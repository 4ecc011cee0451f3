"""Configuration of the simulated cell: one dataclass, a docstring per field (CleanRL style)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from kuka_cell.sim.features import SPACES

WORLDS = ("kuka", "reacher")
TASKS = {"kuka": ("pick", "place", "reach"), "reacher": ("reach",)}
LAYOUTS = {"pick": ("tower", "row"), "place": ("absolute", "relative"), "reach": ("free",)}
OBS_SPACES = SPACES + ("images",)
GRASP_POINTS = ("link", "fingers")  # where X_grip is: CellConfig.grasp_point
TOWER_GAP_MAX = 0.2  # metres: CellConfig.tower_gap is in [0, TOWER_GAP_MAX]


def tower_gap_problem(value) -> str | None:
    """Why ``value`` is no tower gap (CellConfig.tower_gap, TrainConfig.tower_gap, ``evaluate --tower-gap``), or None."""
    if isinstance(value, (int, float)) and 0.0 <= value <= TOWER_GAP_MAX:
        return None
    return f"must be a number in [0, {TOWER_GAP_MAX:g}] metres, got {value!r}"


@dataclass(frozen=True)
class CellConfig:
    world: str = "kuka"
    """Which world: ``kuka`` (Chapter 3 block cell) or ``reacher`` (section 4.4.2)."""
    task: str = "pick"
    """Kuka: ``pick``, ``place`` or ``reach`` (a goal pose given as images, section 4.4.1); Reacher: ``reach``."""
    layout: str = "tower"
    """Pick: ``tower`` (tower on one random side) or ``row`` (towers on two opposite sides);
    Place: ``absolute`` (fixed arm start) or ``relative`` (start on a half-sphere above the tower)."""
    tower_height: int = 3
    """Blocks in the tower, 1..9 (each row tower too; Kuka reach: the tower standing beside the goal)."""
    tower_gap: float = 0.004
    """Pick: the gap between the goal block and each tower, metres, 0..0.2. The default 4 mm is the thesis's
    "adjacent" tower (Figure 3.3). The open hand is far wider than that: coming down with the fingers across a
    diagonal, a finger base lands on the tower and topples it before the fingers close, so with 4 mm the
    displacement measures the yaw of the descent as much as the path; at 3 cm the diagonal hand mostly passes
    beside the tower (test_cell, docs/results/gap)."""
    observation_space: str = "sens"
    """``all``, ``none``, ``sens``, ``sens_no_gr`` (feature vectors) or ``images`` (cameras)."""
    image_size: int = 128
    """Width and height of every camera image, pixels."""
    render_mesh: str = "lowpoly"
    """Kuka arm visual meshes for the cameras: ``lowpoly`` (decimated to 5% of the triangles, kuka_cell.sim.lowpoly;
    the two cameras render about 2.5x as fast, bench/render_views.py) or ``full`` (pybullet_data's originals).
    Physics is the same for both."""
    sens_meridians: int = 16
    """Sensing sphere: number of meridians a (azimuth sectors)."""
    sens_parallels: int = 8
    """Sensing sphere: number of parallels o (polar sectors)."""
    sens_r_max_blocks: float = 40.0
    """Sensing radius r_max in block sizes (40 * 0.05 m = 2 m)."""
    lam: float = 0.0
    """Lambda of eq. 3.8: weight of the block-disturbance penalty."""
    max_steps: int = 50
    """Observations per episode before it is truncated."""
    relative_radius: float = 0.15
    """Place/relative: radius r of the start half-sphere around the goal, metres."""
    grasp_point: str = "fingers"
    """Kuka: where X_grip is. ``fingers`` (the default since session 10): midway between the two finger
    tips in x-y, at the height below, where a grasped block sits (kuka_cell.sim.kuka). ``link``: 0.25 m below the
    last arm link's origin, the point this project used first; it lies 2.4 cm off the centre of the fingers,
    toward the gripper's own +y (world +y at yaw 0), so the fingers reach 2.4 cm further to one side than the
    grasp point says. A policy's card records the point it was trained with (cards that predate this
    setting mean ``link``), and its evaluation, demo and agent_node use the same."""
    grasp_tolerance: float = 0.02
    """Pick: the scripted grasp closes when the grasp point is this close to the goal block centre, metres."""
    place_tolerance: float = 0.015
    """Place: the scripted release opens when the held block is this close to the goal, metres."""
    substeps_max: int = 240
    """Cap on physics substeps (1/240 s each) per step while waiting for the arm to settle."""
    settle_velocity: float = 0.01
    """The arm (rad/s) and blocks (m/s) count as settled below this speed."""
    reacher_success_tolerance: float = 0.02
    """Reacher: the episode succeeds when the fingertip is this close to the goal fingertip, metres."""
    goal: str = "random"
    """Reach tasks: ``random`` (a new goal every episode) or ``fixed`` (one goal for every episode, as the
    thesis's policies that see only z_t need: Kuka the grasp point at (0.55, 0, 0.3), Reacher the joints at
    (0, 1) rad; the blocks still vary)."""
    reach_distance: float = 0.0
    """Reach tasks: how far the start is from the goal (Table 4.2's rows). Kuka: r in blocks (0.05 m), the start
    grasp point is the goal's plus r blocks along a random direction (clipped to the workspace); 0 draws r
    uniformly from [1, 5]. Reacher: the bottom joint's difference in degrees (the elbow as the goal, the sign at
    random); 0 gives a start drawn independently of the goal."""
    reach_tolerance: float = 0.025
    """Kuka reach: success when the grasp point is this close to the goal's, metres (half a block)."""
    reach_terminate: bool = True
    """Reach tasks: end the episode when the state says the goal is reached. ``false`` runs every episode to
    ``max_steps`` (the visual loop: only images may tell the agent it arrived); ``info["at_goal"]`` then says,
    and the episode counts as a success when its last observation is at the goal."""
    reacher_reward: str = "shaped"
    """Reacher's hand-crafted reward: ``shaped`` (-10 d_tip^2, +50 on success) or ``distance`` (eq. 4.1:
    minus the joint-space distance to the goal, no bonus; the baseline of section 4.5)."""

    def __post_init__(self) -> None:
        validate(self)

    def replace(self, **changes) -> CellConfig:
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)


def reach_success_tolerance(world: str) -> float:
    """The reach tasks' state-space success tolerance of ``world`` in the default config, metres (for clients
    that judge success from ``cell_state``: the grasp point for Kuka, the fingertip for Reacher)."""
    d = CellConfig()
    return d.reach_tolerance if world == "kuka" else d.reacher_success_tolerance


def dataclass_field_docs(cls) -> dict[str, str]:
    """Field name -> the docstring under it, read from ``cls``'s source (CleanRL-style config dataclasses)."""
    import ast
    import inspect

    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


def field_docs() -> dict[str, str]:
    """Field name -> its docstring, read from this file (for ROS parameter descriptors and --help)."""
    return dataclass_field_docs(CellConfig)


def validate(cfg: CellConfig) -> None:
    """Raise ValueError naming the first bad field and why."""
    if cfg.world not in WORLDS:
        raise ValueError(f"world must be one of {WORLDS}, got {cfg.world!r}")
    if cfg.task not in TASKS[cfg.world]:
        raise ValueError(f"task for world {cfg.world!r} must be one of {TASKS[cfg.world]}, got {cfg.task!r}")
    if cfg.layout not in LAYOUTS[cfg.task]:
        raise ValueError(f"layout for task {cfg.task!r} must be one of {LAYOUTS[cfg.task]}, got {cfg.layout!r}")
    if not 1 <= cfg.tower_height <= 9:
        raise ValueError(f"tower_height must be in 1..9, got {cfg.tower_height}")
    allowed = OBS_SPACES if cfg.world == "kuka" else ("images", "none")
    if cfg.observation_space not in allowed:
        raise ValueError(f"observation_space for world {cfg.world!r} must be one of {allowed}, got {cfg.observation_space!r}")
    if not 16 <= cfg.image_size <= 1024:
        raise ValueError(f"image_size must be in 16..1024, got {cfg.image_size}")
    if not (1 <= cfg.sens_meridians <= 256 and 1 <= cfg.sens_parallels <= 256):
        raise ValueError("sens_meridians and sens_parallels must be in 1..256")
    for name in ("sens_r_max_blocks", "relative_radius", "grasp_tolerance", "place_tolerance", "settle_velocity",
                 "reacher_success_tolerance", "reach_tolerance"):
        v = getattr(cfg, name)
        if not (isinstance(v, (int, float)) and v > 0 and v == v and v != float("inf")):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if tower_gap_problem(cfg.tower_gap):
        raise ValueError(f"tower_gap {tower_gap_problem(cfg.tower_gap)}")
    if not (cfg.lam >= 0 and cfg.lam != float("inf")):
        raise ValueError(f"lam must be finite and >= 0, got {cfg.lam!r}")
    if cfg.grasp_point not in GRASP_POINTS:
        raise ValueError(f"grasp_point must be one of {GRASP_POINTS}, got {cfg.grasp_point!r}")
    if cfg.render_mesh not in ("lowpoly", "full"):
        raise ValueError(f"render_mesh must be lowpoly or full, got {cfg.render_mesh!r}")
    if not isinstance(cfg.reach_terminate, bool):
        raise ValueError(f"reach_terminate must be true or false, got {cfg.reach_terminate!r}")
    if cfg.goal not in ("random", "fixed"):
        raise ValueError(f"goal must be random or fixed, got {cfg.goal!r}")
    limit = 180.0 if cfg.world == "reacher" else 10.0
    if not (isinstance(cfg.reach_distance, (int, float)) and 0 <= cfg.reach_distance <= limit):
        raise ValueError(f"reach_distance for world {cfg.world!r} must be in [0, {limit:g}] "
                         f"({'degrees' if cfg.world == 'reacher' else 'blocks'}), got {cfg.reach_distance!r}")
    if cfg.reacher_reward not in ("shaped", "distance"):
        raise ValueError(f"reacher_reward must be shaped or distance, got {cfg.reacher_reward!r}")
    if cfg.max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {cfg.max_steps}")
    if not 10 <= cfg.substeps_max <= 10000:
        raise ValueError(f"substeps_max must be in 10..10000, got {cfg.substeps_max}")


CONFIG_FIELDS = tuple(f.name for f in fields(CellConfig))
