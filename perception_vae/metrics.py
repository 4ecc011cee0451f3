"""Latent-structure metrics (pure numpy/SciPy): does latent distance follow state distance?

The thesis (section 4.2) asks the latent space to reflect the state space, and names "the
degree by which the triangle inequality is preserved" as open. Given latents ``z`` (N, d)
and ground-truth states ``s`` (N, k) of the same observations, and for transitions the
actions ``a`` (M, A) with latent steps ``dz`` (M, d):

- **triplet order**: over random triplets (i, j, k), the fraction where the latent
  distances order j and k as the state distances do (``||z_i - z_j|| < ||z_i - z_k||`` iff
  ``||s_i - s_j|| < ||s_i - s_k||``); 0.5 is chance, 1 is perfect.
- **triangle violation rate**: a Euclidean latent distance never breaks the triangle
  inequality, so the question is whether the *reward's* distance does what a state
  distance does along a path. Over triplets where s_k lies between s_i and s_j in the state
  space (``d_s(i,k) + d_s(k,j) <= (1 + slack) d_s(i,j)``), a violation is a latent in which
  k is not between: ``d_z(i,k) + d_z(k,j) > (1 + slack) d_z(i,j)`` with d_z = ||z - z'||.
  The rate is violations / such triplets (lower is better; the reward -d_z^2 of eq. 4.2 then
  rises monotonically along state-space paths through k).
- **Spearman**: rank correlation of latent and state distance over random pairs.
- **action alignment**: mean over transition pairs of |cos(a_i, a_j) - cos(dz_i, dz_j)|, the
  quantity eq. 4.4 asks to be zero, measured on the state VAE's own latent steps (lower is
  better; it applies to the vanilla VAE too, which never saw the actions).
"""
from __future__ import annotations

import numpy as np


def _triplets(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    t = rng.integers(0, n, size=(count, 3))
    ok = (t[:, 0] != t[:, 1]) & (t[:, 0] != t[:, 2]) & (t[:, 1] != t[:, 2])
    return t[ok]


def triplet_order(z, s, count: int = 20000, seed: int = 0) -> float:
    z, s = np.asarray(z, np.float64), np.asarray(s, np.float64)
    t = _triplets(len(z), count, np.random.default_rng(seed))
    dz = np.linalg.norm(z[t[:, 0]] - z[t[:, 1]], axis=1) - np.linalg.norm(z[t[:, 0]] - z[t[:, 2]], axis=1)
    ds = np.linalg.norm(s[t[:, 0]] - s[t[:, 1]], axis=1) - np.linalg.norm(s[t[:, 0]] - s[t[:, 2]], axis=1)
    keep = ds != 0
    return float(np.mean(np.sign(dz[keep]) == np.sign(ds[keep])))


def triangle_violation_rate(z, s, slack: float = 0.1, count: int = 50000, seed: int = 0) -> tuple[float, int]:
    """(violation rate, number of between-triplets it was measured on)."""
    z, s = np.asarray(z, np.float64), np.asarray(s, np.float64)
    t = _triplets(len(z), count, np.random.default_rng(seed))

    def d(x, a, b):
        return np.linalg.norm(x[t[:, a]] - x[t[:, b]], axis=1)

    s_ij, s_ik, s_kj = d(s, 0, 1), d(s, 0, 2), d(s, 2, 1)
    between = (s_ij > 0) & (s_ik + s_kj <= (1 + slack) * s_ij)
    if not between.any():
        return float("nan"), 0
    z_ij, z_ik, z_kj = d(z, 0, 1), d(z, 0, 2), d(z, 2, 1)
    violated = z_ik + z_kj > (1 + slack) * z_ij
    return float(violated[between].mean()), int(between.sum())


def spearman(z, s, count: int = 20000, seed: int = 0) -> float:
    from scipy.stats import spearmanr

    z, s = np.asarray(z, np.float64), np.asarray(s, np.float64)
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, len(z), count), rng.integers(0, len(z), count)
    keep = i != j
    dz = np.linalg.norm(z[i[keep]] - z[j[keep]], axis=1)
    ds = np.linalg.norm(s[i[keep]] - s[j[keep]], axis=1)
    return float(spearmanr(dz, ds).statistic)


def action_alignment(dz, a, count: int = 20000, seed: int = 0) -> float:
    dz, a = np.asarray(dz, np.float64), np.asarray(a, np.float64)
    keep = (np.linalg.norm(a, axis=1) > 0) & (np.linalg.norm(dz, axis=1) > 0)
    dz, a = dz[keep], a[keep]
    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, len(a), count), rng.integers(0, len(a), count)

    def cos(x):
        return np.sum(x[i] * x[j], axis=1) / (np.linalg.norm(x[i], axis=1) * np.linalg.norm(x[j], axis=1))

    return float(np.mean(np.abs(cos(a) - cos(dz))))


def all_metrics(z, s, dz=None, a=None, seed: int = 0) -> dict:
    rate, n = triangle_violation_rate(z, s, seed=seed)
    out = {"triplet_order": triplet_order(z, s, seed=seed), "triangle_violation_rate": rate,
           "triangle_triplets": n, "spearman": spearman(z, s, seed=seed)}
    if dz is not None and a is not None:
        out["action_alignment"] = action_alignment(dz, a, seed=seed)
    return out
