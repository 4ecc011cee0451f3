"""Hand-crafted reward of eq. 3.8 and the per-episode metrics of section 3.5. Pure numpy."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUCCESS_BONUS = 50.0
FAILURE_PENALTY = -1.0


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) xyzw with w >= 0, so q and -q (the same rotation) compare equal."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:4] < 0, -q, q)


def block_configs(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """chi_o = (x, y, z, q) for each block, shape (n, 7), quaternion made canonical."""
    return np.concatenate([np.asarray(pos, np.float64).reshape(-1, 3), canonical_quat(np.reshape(quat, (-1, 4)))], axis=1)


def hand_crafted_reward(
    goal: np.ndarray,
    grip: np.ndarray,
    blocks: np.ndarray,
    blocks0: np.ndarray,
    lam: float = 0.0,
    outcome: str = "running",
    chi: str = "position",
) -> float:
    """R_t = -10 |X_goal - X_grip|^2 + C - 100 lambda sum_i |chi_i^t - chi_i^0|^2  (eq. 3.8).

    ``blocks``/``blocks0`` are (n, 7) block configurations now and at reset (the blocks
    whose disturbance is penalised: every block but the goal block). ``outcome`` is
    ``"success"`` (C = +50), ``"failure"`` (C = -1) or ``"running"`` (C = 0). ``chi``: the
    configuration compared, ``pose`` (position and canonical quaternion) or ``position`` (the
    first three columns): a block turned by an angle theta adds |q - q0|^2 = 2 - 2 cos(theta / 2)
    to the sum in ``pose`` (0.59 for a block tipped over, 90 degrees), in ``position`` only its
    centre's squared shift (about 0.0006 m^2 for the same block: its centre moves some 2.5 cm).

    ``pose`` is the thesis's own definition of a block's configuration (eq. 3.2: x, y, z and orientation
    quaternion q). ``position`` is this project's deviation from it, and the default because at a reduced budget it
    is the reading that reproduces the thesis's Table 3.5: there a Pick policy trained with lambda = 1/36 still
    succeeds (0.944, against 0.928 at lambda = 0). Trained the same
    way here (pick 3, ``none``, 40,960 steps, seed 1, 200 episodes on a tower of 3), ``position`` gives 0.915
    success, ``pose`` 0.000 (every episode a timeout: a tipped block costs about 1.7 a step at lambda = 1/36, so
    the policy learns to keep away from the tower). docs/results/chapter3.md gives the comparison.
    """
    if outcome not in ("running", "success", "failure"):
        raise ValueError(f"outcome must be running/success/failure, got {outcome!r}")
    dist2 = float(np.sum((np.asarray(goal, np.float64) - np.asarray(grip, np.float64)) ** 2))
    b = np.asarray(blocks, np.float64).reshape(-1, 7)
    b0 = np.asarray(blocks0, np.float64).reshape(-1, 7)
    if chi not in ("pose", "position"):
        raise ValueError(f"chi must be pose or position, got {chi!r}")
    cols = slice(0, 7) if chi == "pose" else slice(0, 3)
    disturbance = float(np.sum((b[:, cols] - b0[:, cols]) ** 2))
    bonus = {"running": 0.0, "success": SUCCESS_BONUS, "failure": FAILURE_PENALTY}[outcome]
    return -10.0 * dist2 + bonus - 100.0 * lam * disturbance


def displacement(pos: np.ndarray, pos0: np.ndarray) -> float:
    """Block displacement (section 3.5): total distance the blocks moved from where they started, metres."""
    d = np.asarray(pos, np.float64).reshape(-1, 3) - np.asarray(pos0, np.float64).reshape(-1, 3)
    return float(np.sum(np.linalg.norm(d, axis=1)))


@dataclass
class EpisodeSummary:
    """The four indicators of section 3.5 over a set of episodes (Tables 3.2-3.5)."""

    episodes: int
    success_rate: float
    mean_trace: float
    mean_displacement: float
    mean_displacement_success: float  # NaN when no episode succeeded

    def as_row(self) -> dict:
        return {
            "episodes": self.episodes,
            "success_rate": self.success_rate,
            "trace": self.mean_trace,
            "displacement": self.mean_displacement,
            "displacement_success": self.mean_displacement_success,
        }


def summarise(metrics: list[dict]) -> EpisodeSummary:
    """Aggregate per-episode ``info["episode_metrics"]`` dicts into the table indicators."""
    if not metrics:
        raise ValueError("no episodes to summarise")
    success = np.array([bool(m["success"]) for m in metrics])
    trace = np.array([m["trace"] for m in metrics], dtype=np.float64)
    disp = np.array([m["displacement"] for m in metrics], dtype=np.float64)
    disp_s = float(disp[success].mean()) if success.any() else float("nan")
    return EpisodeSummary(len(metrics), float(success.mean()), float(trace.mean()), float(disp.mean()), disp_s)
