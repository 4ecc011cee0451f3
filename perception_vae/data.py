"""VAE training data: ``(o_t, a_t, o_t+1)`` triples, collected from the simulator or taken from a bag.

**Format.** The npz format of ``kuka-cell dataset from-bag``: ``obs`` and ``next_obs``
uint8 (N, H, W, C), ``actions`` float32 (N, A), ``episode`` and ``step`` int64 (N,).
A *dataset* is one such file, or a folder of **shards** ``shard_00000.npz``,
``shard_00001.npz``, ... (``kuka-cell collect`` writes these, ``shard_size`` triples
each) with ``index.json`` listing them, their sizes and how they were made. Datasets
larger than memory stream: :class:`TripleShards` holds one shard at a time (a 500-triple
Kuka shard is ~100 MB), so 10^6 images need 100 GB of disk, not of RAM.

**Collection** (section 4.5: "varying blocks' coordinates and the number of blocks"):
each episode draws its world configuration and seed from the run's seed: Kuka, half the
episodes Pick with a tower of 1..9 blocks (or a row), blocks anywhere in the goal region,
half Reach (the goal-image task of section 4.4.1: a random goal pose, a start 1..5 blocks
from it, a tower of 1..4 blocks beside it), so the latent space has seen the poses the
visual loop asks for; Reacher with random start and goal configurations. The exploration policy is ``random`` (uniform shifts in
[-1, 1] times the environment's action scale), ``unit`` (one of the 2A signed unit
actions of Figure 4.5, times ``unit_scale``) or ``mix`` (each step one or the other).
Same seed, same bytes. An interrupted collection (Ctrl-C, SIGTERM) writes what it has, the
episode cut short included, with an ``index.json`` marked ``interrupted``: a dataset that trains.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kuka_sim.config import WORLD_RULES, CellConfig
from kuka_sim.envs import CellEnv

KEYS = ("obs", "actions", "next_obs", "episode", "step")


def unit_actions(n: int) -> np.ndarray:
    """The 2n signed unit actions (+e_1, -e_1, +e_2, ...), as Figure 4.5 uses them."""
    eye = np.eye(n, dtype=np.float32)
    return np.stack([s * eye[i] for i in range(n) for s in (1.0, -1.0)])


def exploration_action(rng: np.random.Generator, n: int, policy: str, unit_scale: float) -> np.ndarray:
    kind = policy if policy != "mix" else ("random" if rng.random() < 0.5 else "unit")
    if kind == "random":
        return rng.uniform(-1.0, 1.0, n).astype(np.float32)
    if kind == "unit":
        units = unit_actions(n)
        return (units[rng.integers(len(units))] * unit_scale).astype(np.float32)
    raise ValueError(f"policy must be random, unit or mix, got {policy!r}")


def _kuka_episode(rng: np.random.Generator, image_size: int, grasp_point: str | None) -> dict:
    """Half Reach (towers of 1..4 beside the goal), half Pick (towers or rows of 1..9)."""
    point = {} if grasp_point is None else {"grasp_point": grasp_point}
    if rng.random() < 0.5:
        return {"world": "kuka", "task": "reach", "layout": "free", "goal": "random",
                "tower_height": int(rng.integers(1, 5)), "observation_space": "images", "image_size": image_size} | point
    return {"world": "kuka", "task": "pick", "layout": "row" if rng.random() < 0.2 else "tower",
            "tower_height": int(rng.integers(1, 10)), "observation_space": "images", "image_size": image_size} | point


def _reacher_episode(rng: np.random.Generator, image_size: int, grasp_point: str | None) -> dict:
    return {"world": "reacher", "task": "reach", "layout": "free", "observation_space": "images",
            "image_size": image_size}


EPISODES = {"kuka": _kuka_episode, "reacher": _reacher_episode}
"""Each world's cells of collected episodes."""


def episode_kwargs(world: str, rng: np.random.Generator, image_size: int, grasp_point: str | None = None) -> dict:
    """The cell of one collected episode of ``world`` (:data:`EPISODES`); ``grasp_point`` None: the default."""
    return EPISODES[world](rng, image_size, grasp_point)


class CollectionInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) ended :func:`collect`; ``index`` is the written ``index.json`` of what it kept."""

    def __init__(self, index: dict):
        super().__init__("collection interrupted")
        self.index = index


class ShardWriter:
    """Triples into ``shard_00000.npz``, ``shard_00001.npz``, ... of ``shard_size`` each (written whole, then renamed:
    a shard on disk is always complete)."""

    def __init__(self, out: Path, shard_size: int):
        self.out, self.shard_size = out, shard_size
        self.buf = {k: [] for k in KEYS}
        self.shards: list[dict] = []
        self.total = 0

    def add(self, obs, action, nxt, episode: int, step: int) -> None:
        for key, v in zip(KEYS, (obs, action, nxt, episode, step)):
            self.buf[key].append(v)
        self.total += 1
        if len(self.buf["obs"]) >= self.shard_size:
            self.flush()

    def flush(self) -> None:
        if not self.buf["obs"]:
            return
        name = f"shard_{len(self.shards):05d}.npz"
        b = self.buf
        arrays = {"obs": np.stack(b["obs"]), "actions": np.stack(b["actions"]), "next_obs": np.stack(b["next_obs"]),
                  "episode": np.asarray(b["episode"], np.int64), "step": np.asarray(b["step"], np.int64)}
        tmp = self.out / (name + ".partial.npz")
        # compressed: the rendered images deflate to about a quarter (a 1000-episode Kuka collection, 3.8 GB raw); the
        # zip entries carry fixed dates, so the same seed still gives the same bytes
        np.savez_compressed(tmp, **arrays)
        tmp.rename(self.out / name)
        self.shards.append({"file": name, "triples": int(len(arrays["obs"])), "bytes": (self.out / name).stat().st_size})
        self.buf = {k: [] for k in KEYS}


def collect_episode(env, rng: np.random.Generator, writer: ShardWriter, ep: int, steps: int, policy: str,
                    unit_scale: float, should_stop=None) -> None:
    """One episode of exploration actions into ``writer`` (the action as the cell applies it: scaled)."""
    obs, _ = env.reset(seed=int(rng.integers(0, 2**62)))
    n = env.action_space.shape[0]
    for k in range(steps):
        if should_stop is not None and should_stop():
            raise KeyboardInterrupt
        a = exploration_action(rng, n, policy, unit_scale)
        nxt, _, term, trunc, _ = env.step(a)
        writer.add(obs, a * env.action_scale.astype(np.float32), nxt, ep, k + 1)
        obs = nxt
        if term or trunc:
            return


def collect(out: Path, world: str = "kuka", episodes: int = 100, steps: int = 20, policy: str = "mix",
            seed: int = 0, shard_size: int = 500, image_size: int = 128, unit_scale: float = 0.5,
            progress: bool = True, grasp_point: str | None = None, should_stop=None) -> dict:
    """Write ``episodes`` x up to ``steps`` triples as shards into ``out``; returns the index. ``grasp_point``
    (Kuka): the cells' X_grip, None for the default (the index records which).

    Ctrl-C (KeyboardInterrupt) keeps what was collected. ``should_stop()`` (polled before each step) ends the
    collection the same way, but only there, between steps: a signal handler that sets a flag for it cannot
    cut a cell's construction in half (``kuka-cell collect`` does this; an interrupt raised inside
    pybullet_utils' BulletClient.__init__ left a client whose ``__del__`` printed a traceback)."""
    # the cell's own check (before anything is written) and its default
    grasp_point = CellConfig(**({} if grasp_point is None else {"grasp_point": grasp_point})).grasp_point
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; not overwriting")
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    writer = ShardWriter(out, shard_size)
    env, done, interrupted = None, 0, False
    bar = tqdm(total=episodes, unit="ep", desc=f"collect {world}", disable=not progress)
    try:
        for ep in range(episodes):
            kw = episode_kwargs(world, rng, image_size, grasp_point)
            if env is not None:
                env.close()
            env = CellEnv(**kw, max_steps=steps + 1)
            collect_episode(env, rng, writer, ep, steps, policy, unit_scale, should_stop)
            done += 1
            bar.update(1)
            bar.set_postfix(triples=writer.total)
    except KeyboardInterrupt:  # Ctrl-C (or SIGTERM, see collect.py): keep what was collected, as a usable dataset
        interrupted = True
    finally:
        if env is not None:
            env.close()
        bar.close()
    writer.flush()
    index = {"format": "kuka_cell triples v1", "world": world, "episodes": episodes, "steps": steps, "policy": policy,
             "seed": seed, "image_size": image_size, "unit_scale": unit_scale, "triples": writer.total,
             "shards": writer.shards}
    if WORLD_RULES[world].grasp_point:
        index["grasp_point"] = grasp_point
    if interrupted:  # the triples of the episode cut short are kept too: each is a whole (o_t, a_t, o_t+1)
        index.update({"interrupted": True, "episodes_finished": done})
    (out / "index.json").write_text(json.dumps(index, indent=2) + "\n")
    if interrupted:
        raise CollectionInterrupted(index)
    return index


def dataset_files(path: Path) -> list[Path]:
    """The npz files of a dataset: one file, or a shard folder (its index.json order)."""
    path = Path(path)
    if path.is_file():
        return [path]
    index = path / "index.json"
    if not index.exists():
        raise FileNotFoundError(f"{path} is neither an npz file nor a dataset folder with index.json")
    return [path / s["file"] for s in json.loads(index.read_text())["shards"]]


def open_triples(f: Path):
    """``np.load`` of a triples file (no pickles), or a ValueError that says what is wrong with it."""

    try:
        z = np.load(f, allow_pickle=False)
    except OSError as exc:
        raise ValueError(f"cannot read {f}: {exc.strerror or exc}") from None
    except (ValueError, EOFError, zipfile.BadZipFile):  # numpy's text would suggest loading pickles: not repeated
        raise ValueError(f"{f} is not a triples npz file (not a NumPy .npz archive, or a damaged one)") from None
    if not hasattr(z, "files"):
        raise ValueError(f"{f} is a single .npy array, not a triples npz file")
    missing = [k for k in ("obs", "actions", "next_obs") if k not in z.files]
    if missing:
        z.close()
        raise ValueError(f"{f} lacks {missing}; not a triples file")
    return z


class TripleShards:
    """Iterates minibatches over shard files, one shard in memory at a time (shuffled within it)."""

    def __init__(self, files: list[Path], batch_size: int = 32, seed: int = 0, episodes: set | None = None,
                 exclude: bool = False):
        self.files, self.batch_size = list(files), batch_size
        self.rng = np.random.default_rng(seed)
        self.episodes, self.exclude = episodes, exclude

    def _load(self, f: Path, keys: tuple[str, ...] | None = None) -> dict:
        with open_triples(f) as z:
            d = {k: z[k] for k in (z.files if keys is None else [k for k in keys if k in z.files])}
        if self.episodes is not None and "episode" in d:
            keep = np.isin(d["episode"], list(self.episodes))
            keep = ~keep if self.exclude else keep
            d = {k: v[keep] for k, v in d.items()}
        return d

    def shapes(self) -> tuple[tuple, int]:
        with open_triples(self.files[0]) as z:
            return tuple(z["obs"].shape[1:]), int(z["actions"].shape[1])

    def count(self) -> int:
        """Triples in this selection (reads only the small ``episode`` and ``actions`` arrays)."""
        return sum(len(self._load(f, ("actions", "episode"))["actions"]) for f in self.files)

    def __iter__(self):
        """One pass: shards in a random order, shuffled within each; a shard's last partial batch is carried
        into the next shard, so shards smaller than a batch still train (only the pass's final remainder is
        dropped). Memory: one shard plus less than one batch."""
        keys = ("obs", "actions", "next_obs")
        carry = None
        for i in self.rng.permutation(len(self.files)):
            d = self._load(self.files[i])
            order = self.rng.permutation(len(d["obs"]))
            d = {k: d[k][order] for k in keys}
            if carry is not None:
                d = {k: np.concatenate([carry[k], d[k]]) for k in keys}
            n = len(d["obs"]) - len(d["obs"]) % self.batch_size
            for s in range(0, n, self.batch_size):
                yield d["obs"][s:s + self.batch_size], d["actions"][s:s + self.batch_size], \
                    d["next_obs"][s:s + self.batch_size]
            carry = {k: d[k][n:] for k in keys}

    def head(self, limit: int) -> dict:
        """The first ``limit`` triples of the selection in file order, reading no more shards than it needs
        (the held-out error is measured on these: bounded memory however large the held-out split is)."""
        parts, n = [], 0
        for f in self.files:
            if n >= limit:
                break
            d = self._load(f)
            parts.append({k: d[k][:limit - n] for k in ("obs", "actions", "next_obs")})
            n += len(parts[-1]["obs"])
        if not parts:
            return {"obs": np.zeros((0,)), "actions": np.zeros((0,)), "next_obs": np.zeros((0,))}
        return {k: np.concatenate([p[k] for p in parts]) for k in ("obs", "actions", "next_obs")}


def split_episodes(files: list[Path], heldout: float, seed: int) -> set:
    """Episodes held out for evaluation: a fraction of the datasets' episode ids, by seed. Ids are
    per dataset (``collect`` numbers its episodes from 0), so with several datasets an id holds out that
    episode of each: whole episodes still never train."""
    ids = []
    for f in files:
        with open_triples(f) as z:
            ids += sorted(set(z["episode"].tolist())) if "episode" in z.files else []
    ids = sorted(set(ids))
    rng = np.random.default_rng(seed)
    n = max(1, int(round(heldout * len(ids)))) if ids and heldout > 0 else 0
    return set(rng.choice(ids, size=n, replace=False).tolist()) if n else set()
