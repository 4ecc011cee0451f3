"""Training configuration of the agent: one dataclass, a docstring per field (CleanRL style).

Pure Python (no rclpy, no torch): the CLI, the model card and the checkpoints all carry a
``TrainConfig`` as a plain dict, so a saved policy tells how it was made.
"""
from __future__ import annotations

from dataclasses import asdict, fields, replace
from typing import Annotated, Literal

from pydantic import Field, StrictBool
from pydantic.dataclasses import dataclass

from cell_base import params
from cell_base.params import SETTINGS, one_line_errors
from cell_base.paths import PACKAGE_PARENT
from kuka_sim.config import (
    LAYOUTS,
    REACH_DISTANCE_MAX,
    TASK_RULES,
    WORLD_RULES,
    Chi,
    Degrees,
    Goal,
    GraspPoint,
    Lam,
    Layout,
    MaxSteps,
    ReacherBounds,
    ReacherStart,
    Task,
    TowerGap,
    TowerHeight,
    World,
    reacher_start_problem,
)
from perception_vae.bundled_models import BUNDLED_VAE
from perception_vae.core import ENGINES

Algo = Literal["ppo", "ddpg", "sac", "tqc"]
Obs = Literal["all", "none", "sens", "sens_no_gr", "latent"]
Reward = Literal["hand-crafted", "state-similarity"]
Engine = Literal[ENGINES]
ALGOS: tuple[str, ...] = Algo.__args__
OBS: tuple[str, ...] = Obs.__args__
FEATURE_SPACES = OBS[:-1]
OFF_POLICY = ("ddpg", "sac", "tqc")
"""The learners with a replay buffer (train_freq, gradient_steps, tau, buffer_size, learning_starts)."""
CPU_AFFINITIES = ("auto", "none")
"""Where training's processes run (``TrainConfig.cpu_affinity``; rl_agent.workers)."""
REWARDS: tuple[str, ...] = Reward.__args__


@one_line_errors
@dataclass(frozen=True, config=SETTINGS)
class TrainConfig:
    """How a policy is trained: the cell (the types of kuka_sim.config), the learner, the budget."""

    algo: Algo = "ppo"
    """``ppo`` (the thesis's algorithm), ``ddpg`` (its comparison, section 3.5.1), or the off-policy learners
    ``sac`` and ``tqc`` (sb3-contrib's Truncated Quantile Critics); ``her`` for goal-conditioned latent
    policies. An algorithm with a file in ``rl_agent/hyperparams/`` takes its task's settings from it, for every
    setting the command line does not give (rl_agent.hyperparams)."""
    world: World = "kuka"
    """``kuka`` or ``reacher`` (reach only, section 4.4.2)."""
    task: Task = "pick"
    """``pick`` or ``place`` (section 3.4), or ``reach`` (a goal given as images, section 4.4)."""
    layout: Literal["", Layout] = ""
    """Pick: ``tower``/``row``; Place: ``absolute``/``relative``; reach: ``free``; empty: the first of these."""
    tower_height: TowerHeight = 3
    """Blocks in the training tower, 1..9 (the thesis trains Pick on 3 and Place on 4)."""
    tower_gap: TowerGap = 0.004
    """Pick: the gap between the goal block and its tower, metres (kuka_sim's CellConfig; 0.004, the thesis's
    adjacent tower, unless an experiment asks otherwise)."""
    obs: Obs = "sens"
    """Feature space: ``all`` (padded to ``all_max_blocks``), ``none``, ``sens`` or ``sens_no_gr``; or ``latent``
    (the encoder mean of the cameras' images under ``vae``, rl_agent.visual)."""
    reward: Reward = "hand-crafted"
    """``hand-crafted`` (the cell's own: eq. 3.8, or eq. 4.1 for reach) or ``state-similarity``
    (-||z_t - z_goal||^2, eq. 4.2; needs ``obs=latent``)."""
    vae: str = ""
    """``obs=latent``: the VAE checkpoint (perception_vae) that encodes the images (empty: the world's bundled
    one)."""
    encoder_engine: Engine = "auto"
    """``obs=latent``: what runs the encoder, in-process and in the perception_nodes of ``--cells``
    (perception_vae.core): ``auto`` is onnxruntime on the CPU when it imports, else torch. The two give
    latents within 3e-7 of each other, but training adds up those differences: the same command and seed give
    the same policy bit for bit only on the same engine, so the card records the one that ran."""
    goal_conditioned: StrictBool = False
    """``obs=latent``: observe the goal's latent beside z_t (a policy for any goal image), see ``goal_input``."""
    goal_input: Literal["stack", "difference"] = "stack"
    """``goal_conditioned``: ``stack`` observes [z_t, z_goal]; ``difference`` observes [z_t, z_goal - z_t], the
    way to the goal, which an action-regularised latent makes close to linear in the actions (eq. 4.6)."""
    her: StrictBool = False
    """``goal_conditioned``, off-policy: SB3's HerReplayBuffer relabels stored steps with goals reached later in
    their episode (hindsight experience replay, "future" strategy), with the same reward -||z - z_goal||^2 on
    the relabelled latent goal. The learner sees {observation: z_t, achieved_goal: z_t, desired_goal: z_goal}; the
    policy takes [z_t, z_goal] like ``goal_input=stack``. Trained on raw latents (no VecNormalize: the encoder
    mean is already near unit scale by its KL term, and relabelled goals must stay comparable)."""
    buffer_size: Annotated[int, Field(ge=1)] = 1_000_000
    """Off-policy: replay buffer transitions (SB3's default; memory grows as it fills: a latent step with
    HER's dict is about 6 KB)."""
    learning_starts: Annotated[int, Field(ge=0)] = 100
    """Off-policy: environment steps of random actions before the first gradient step (SB3's default)."""
    train_freq: Annotated[int, Field(ge=1)] = 1
    """Off-policy: steps of each environment between updates (SB3's default 1)."""
    gradient_steps: Annotated[int, Field(ge=-1)] = 1
    """Off-policy: gradient steps per update (-1: as many as the environment steps collected; 0: none)."""
    tau: Annotated[float, Field(gt=0.0, le=1.0)] = 0.005
    """Off-policy: the target networks' soft update coefficient (SB3's default)."""
    top_quantiles_to_drop: Annotated[int, Field(ge=0)] = 2
    """``tqc``: quantiles dropped per critic network from the top of the target distribution (sb3-contrib's
    default 2 of 25), what keeps TQC's value estimate from rising past the returns."""
    goal: Goal = "fixed"
    """Reach: ``fixed`` (one goal pose for every episode, as the thesis's z_t-only policies need) or ``random``."""
    reach_distance: Annotated[float, Field(ge=0.0, le=REACH_DISTANCE_MAX["reacher"])] = 0.0
    """Reach: the start's distance from the goal (Kuka blocks, Reacher degrees; 0: Kuka 1..5 blocks at random,
    Reacher a random start), see kuka_sim's CellConfig."""
    reacher_bounds: ReacherBounds = "open"
    """Reacher: ``open`` (the bottom joint wraps, the elbow bends to +-3 rad) or ``thesis`` (the bottom joint
    stops at +-180 degrees, the elbow at +-90: no path through the board's centre); see kuka_sim's
    CellConfig."""
    reacher_goal_base: Degrees = 0.0
    """Reacher, ``goal=fixed``: the goal's bottom-joint angle, degrees (160: the stops 20 degrees from the goal);
    see kuka_sim's CellConfig."""
    reacher_start: ReacherStart = "clear"
    """Reacher, ``reach_distance`` > 0: ``clear`` (the start's direct path to the goal is free) or
    ``across_stop`` (``thesis`` bounds: the direct path runs through the bottom joint's stop); see kuka_sim's
    CellConfig."""
    lam: Lam = 0.0
    """Lambda of eq. 3.8 (block-disturbance penalty); with ``lam_delay``/``lam_warmup``, the value it reaches."""
    lam_delay: Annotated[int, Field(ge=0)] = 0
    """Environment steps trained at lambda = 0 before ``lam_warmup`` begins (a curriculum: first learn to do the
    task, then to do it without disturbing the tower). 0: no delay."""
    lam_warmup: Annotated[int, Field(ge=0)] = 0
    """Environment steps over which lambda rises linearly from 0 to ``lam``, after ``lam_delay`` (set in every
    environment at the start of each rollout, logged as ``train/lam``). 0: ``lam`` from the first step (after
    the delay)."""
    chi: Chi = "position"
    """Eq. 3.8's block configuration chi_i: ``position`` (the centre only) or ``pose`` (position and orientation);
    see kuka_sim's CellConfig. A card that predates this setting means ``pose``."""
    grasp_point: GraspPoint = "fingers"
    """Kuka: where the cell puts X_grip, ``fingers`` (midway between the finger tips) or ``link`` (the first
    default; see kuka_sim's CellConfig). A policy's card records it, and its evaluation and agent use the
    same; a card that predates this setting means ``link``."""
    max_steps: MaxSteps = 50
    """Observations per episode before truncation."""
    total_steps: Annotated[int, Field(ge=1)] = 200_000
    """Environment steps to train for (summed over the parallel environments)."""
    n_envs: Annotated[int, Field(ge=0)] = 0
    """Parallel in-process environments (SubprocVecEnv); 0: one per core."""
    seed: Annotated[int, Field(ge=0, lt=2**31)] = 0
    """Seed of the learner and of every environment (env k gets seed + k)."""
    n_steps: Annotated[int, Field(ge=1)] = 256
    """PPO: steps per environment per update (the rollout is n_steps * n_envs)."""
    batch_size: Annotated[int, Field(ge=1)] = 128
    """PPO and the off-policy learners: minibatch size."""
    n_epochs: Annotated[int, Field(ge=1)] = 10
    """PPO: optimisation epochs per rollout."""
    learning_rate: Annotated[float, Field(gt=0.0, lt=1.0)] = 3e-4
    """Adam learning rate."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """``constant``, or ``linear``: the learning rate falls linearly from ``learning_rate`` to 0 at
    ``total_steps`` (SB3's LinearSchedule, the rl-zoo's usual PPO setting). A resumed run keeps the schedule
    over its new ``total_steps``."""
    rollout_loop: Literal["sb3", "overlapped"] = "sb3"
    """PPO's rollout loop: ``sb3`` (stable-baselines3's own) or ``overlapped`` (``rl_agent.overlapped_ppo``: a step's
    bookkeeping runs after the next actions are sent, while the environments compute; same parameters). Measured
    slower on a 2-core machine, where the learner shares its CPUs with the environments (``bench/agent_speed.py``,
    0.83x-0.93x of its rate, medians); it can pay where the environments run on CPUs of their own
    (``--attach`` cells on other machines)."""
    gamma: Annotated[float, Field(gt=0.0, le=1.0)] = 0.99
    """Discount factor."""
    ent_coef: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    """PPO: entropy bonus."""
    log_std_init: Annotated[float, Field(allow_inf_nan=False)] = -1.5
    """PPO: initial log standard deviation of the Gaussian policy, in normalised action units. The
    default -1.5 (std 0.22, i.e. 2 cm of the 0.1 m action scale) explores finely enough to find the
    2 cm grasp; SB3's default 0.0 (10 cm) mostly pushes the goal block away and learns to fail early."""
    net: tuple[Annotated[int, Field(ge=1)], ...] = (128, 128)
    """Hidden layer sizes of the policy and value networks."""
    normalize: StrictBool = True
    """Running normalisation of observations and rewards (VecNormalize), saved beside the model (not with ``her``)."""
    checkpoint_every: Annotated[int, Field(ge=1)] = 20_000
    """Save a checkpoint (model + normalisation) every this many environment steps."""
    eval_episodes: Annotated[int, Field(ge=0)] = 100
    """Episodes of the evaluation written into the model card at the end (0: none)."""
    select_episodes: Annotated[int, Field(ge=0)] = 0
    """Score each checkpoint by this many deterministic episodes on the training cell as it is saved, and keep
    the best as ``RUN/best`` (``rl_agent.selection``; ``kuka-cell select-policy RUN`` does it afterwards). 0: none.
    Feature policies only."""
    all_max_blocks: Annotated[int, Field(ge=1)] = 19
    """``all`` only: blocks in the padded observation (19 = a row of two 9-block towers + goal block)."""
    busy_wait_us: Annotated[int, Field(ge=0, le=100_000)] = 0
    """Through the graph: the learner polls for each step's messages this many microseconds before sleeping,
    and the perception_nodes that ``--cells`` starts (latent runs) get it as their ``busy_wait_us``. Latency
    for CPU: worth it where each process has a core of its own (bench/agent_speed.py measures it)."""
    cpu_affinity: Literal["auto", "none"] = "auto"
    """``auto``: in-process, SubprocVecEnv worker i runs on CPU i mod n; through the graph, ``--cells 1`` runs
    its cell on the learner's CPU and ``--cells N`` cell i on CPU i-1 mod n (the learner unpinned); cells
    with a perception_node are not pinned. Lockstep hand-overs then stay on one CPU (rl_agent.workers,
    measured there). ``none``: the OS places every process."""
    device: str = "auto"
    """torch device of the learner: ``auto`` (GPU when torch sees one), ``cpu``, ``cuda``."""

    def __post_init__(self) -> None:
        if self.obs == "latent" and not self.vae:  # the world's bundled VAE, named as cards name bundled models
            object.__setattr__(self, "vae", str(BUNDLED_VAE[self.world].relative_to(PACKAGE_PARENT)))
        if problem := combination_problem(self):
            raise ValueError(problem)

    def replace(self, **changes) -> TrainConfig:
        return replace(self, **changes)

    @property
    def lam_scheduled(self) -> bool:
        """Whether lambda changes during training (``lam_delay`` or ``lam_warmup``)."""
        return bool(self.lam_delay or self.lam_warmup)

    def lam_at(self, env_steps: int) -> float:
        """Lambda of eq. 3.8 after ``env_steps`` environment steps of training: 0 until ``lam_delay``, then a
        linear rise over ``lam_warmup`` steps to ``lam``."""
        t = env_steps - self.lam_delay
        if t < 0:
            return 0.0
        if self.lam_warmup <= 0 or t >= self.lam_warmup:
            return self.lam
        return self.lam * t / self.lam_warmup

    @property
    def normalized(self) -> bool:
        """Whether training wraps the envs in VecNormalize (and the policy carries its statistics)."""
        return self.normalize and not self.her

    @property
    def resolved_layout(self) -> str:
        return self.layout or TASK_RULES[self.task].headline_layout

    def env_kwargs(self) -> dict:
        """CellConfig fields of the training environments."""
        kw = {"world": self.world, "task": self.task, "layout": self.resolved_layout, "max_steps": self.max_steps,
              "observation_space": "images" if self.obs == "latent" else self.obs}
        world, task = WORLD_RULES[self.world], TASK_RULES[self.task]
        if world.grasp_point:  # the Kuka's blocks and arm
            kw.update(tower_height=self.tower_height, lam=self.lam, grasp_point=self.grasp_point)
            if task.tower_gap:
                kw["tower_gap"] = self.tower_gap
            if not task.goal_images:
                kw["chi"] = self.chi
        if task.goal_images:
            kw.update(goal=self.goal, reach_distance=self.reach_distance)
            if self.obs == "latent":
                kw["reach_terminate"] = False  # learning from images only: the state never ends an episode
        if world.joint_bounds:  # the Reacher
            kw["reacher_reward"] = "distance"  # eq. 4.1, the hand-crafted baseline
            if self.reacher_bounds != "open":  # (a card without it is an open world)
                kw["reacher_bounds"] = self.reacher_bounds
            for name in ("reacher_goal_base", "reacher_start"):  # (a card without them has the defaults)
                if getattr(self, name) != getattr(TrainConfig, name):
                    kw[name] = getattr(self, name)
        return kw

    def as_dict(self) -> dict:
        d = asdict(self)
        d["net"] = list(self.net)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown training settings {sorted(unknown)}")
        d = dict(d)
        if "net" in d:
            d["net"] = tuple(int(x) for x in d["net"])
        return cls(**legacy_settings(d))


LEGACY_GRASP_POINT = "link"
"""What a Kuka card or config.json that does not name a grasp point was trained with: the link point, the first
default (cards and configs written before the setting existed, or before ``env_kwargs`` always recorded it)."""
LEGACY_CHI = "pose"
"""What a Kuka pick or place card or config that does not name eq. 3.8's chi was trained with: the block's pose,
the only reading before the setting existed."""


def legacy_settings(d: dict) -> dict:
    """A config or ``env_kwargs`` dict with what it leaves out read as it was meant when it was written, not as
    today's defaults: a Kuka cell without ``grasp_point`` is a ``link`` cell (LEGACY_GRASP_POINT), a Kuka pick or
    place cell without ``chi`` a ``pose`` one (LEGACY_CHI)."""
    d = dict(d)
    if d and WORLD_RULES[d.get("world", "kuka")].grasp_point:
        d.setdefault("grasp_point", LEGACY_GRASP_POINT)
        if not TASK_RULES[d.get("task", "pick")].goal_images:
            d.setdefault("chi", LEGACY_CHI)
    return d


def card_env_kwargs(env_kwargs: dict) -> dict:
    """A card's ``env_kwargs`` read as it was meant when it was written (``legacy_settings``)."""
    return legacy_settings(env_kwargs)


_OFF = (("algo", OFF_POLICY),)
HELP_GROUPS = (
    ("common", (), ("algo", "task", "layout", "tower_height", "obs", "lam", "total_steps", "n_envs", "seed", "device")),
    ("the cell", (), ("world", "tower_gap", "chi", "grasp_point", "max_steps", "all_max_blocks")),
    ("eq. 3.8's lambda schedule", (), ("lam_delay", "lam_warmup")),
    ("learning from pictures (obs latent)", (("obs", ("latent",)),),
     ("vae", "encoder_engine", "reward", "goal_conditioned", "goal_input", "her")),
    ("reach (goal images)", (("task", ("reach",)),), ("goal", "reach_distance", "reacher_bounds", "reacher_goal_base",
                                                      "reacher_start")),
    ("every learner", (), ("learning_rate", "lr_schedule", "gamma", "batch_size", "net", "normalize")),
    ("PPO", (("algo", ("ppo",)),), ("n_steps", "n_epochs", "ent_coef", "log_std_init", "rollout_loop")),
    ("off-policy (ddpg, sac, tqc)", _OFF, ("buffer_size", "learning_starts", "train_freq", "gradient_steps", "tau")),
    ("TQC", (("algo", ("tqc",)),), ("top_quantiles_to_drop",)),
    ("checkpoints and evaluation", (), ("checkpoint_every", "eval_episodes", "select_episodes")),
    ("processes", (), ("busy_wait_us", "cpu_affinity")),
)
"""``train-agent --help``'s groups of TrainConfig's fields: (heading, when it matters, fields), every field once."""


def field_docs() -> dict[str, str]:
    """Field name -> its docstring (for --help)."""
    return params.field_docs(TrainConfig)


def combination_problem(c: TrainConfig) -> str | None:
    """What is wrong with the settings of ``c`` together (each field alone is checked by its type), or None."""
    reacher = reacher_start_problem(c)
    rules = [
        (c.world == "reacher" and c.task != "reach", f"task must be reach for reacher, got {c.task!r}"),
        (bool(c.layout) and c.layout not in LAYOUTS[c.task],
         f"layout for {c.task} must be one of {LAYOUTS[c.task]}, got {c.layout!r}"),
        (c.world != "reacher" and c.reacher_bounds != "open",
         f"reacher_bounds is Reacher's, got {c.reacher_bounds!r} for world {c.world!r}"),
        (bool(reacher), reacher),
        (c.world == "reacher" and c.obs not in ("none", "latent"),
         f"obs must be one of ('none', 'latent') for reacher, got {c.obs!r}"),
        (c.reach_distance > REACH_DISTANCE_MAX[c.world],
         f"reach_distance for {c.world} must be at most {REACH_DISTANCE_MAX[c.world]:g}, got {c.reach_distance!r}"),
        (c.obs != "latent" and (c.reward == "state-similarity" or c.goal_conditioned),
         "reward=state-similarity and goal_conditioned need obs=latent"),
        (c.obs != "latent" and c.encoder_engine != "auto",
         f"encoder_engine runs the VAE of obs=latent, got {c.encoder_engine!r} for obs {c.obs!r}"),
        (c.lam_scheduled and not (c.lam > 0 and c.world == "kuka" and c.task != "reach"),
         "lam_delay and lam_warmup schedule eq. 3.8's lambda: they need lam > 0 on a Kuka pick or place task"),
        (bool(c.select_episodes) and c.obs == "latent",
         "select_episodes scores feature policies; a latent policy's evaluation needs its VAE"),
        (c.her and not (c.goal_conditioned and c.algo in OFF_POLICY),
         "her needs goal_conditioned (obs=latent) and an off-policy algo (sac, tqc or ddpg)"),
        (c.algo != "tqc" and c.top_quantiles_to_drop != 2, "top_quantiles_to_drop is tqc's"),
        (c.her and c.goal_input != "stack", "her observes the goal as desired_goal: goal_input must be stack"),
        (c.her and c.learning_starts <= c.max_steps,
         "her samples from finished episodes: learning_starts must exceed max_steps"),
        (not c.net, "net must be positive layer sizes, got ()"),
        (c.obs == "all" and c.all_max_blocks < 1 + 2 * 9,
         "all_max_blocks must be at least 19 (the largest cell: a row of two 9-block towers)"),
    ]
    return next((why for broken, why in rules if broken), None)
