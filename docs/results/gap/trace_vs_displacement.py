"""Per episode, does the block displacement go with the length of the path? Spearman's rho (SciPy) between the
execution trace and the displacement of the episodes in the ``evaluate --episodes-out`` files given, and the mean
displacement of short and long episodes.

    .venv/bin/python docs/results/gap/trace_vs_displacement.py EPISODES.jsonl [...]
"""
from __future__ import annotations

import json
import sys

import numpy as np
from scipy.stats import spearmanr

for path in sys.argv[1:]:
    eps = [json.loads(line) for line in open(path)]
    t = np.array([e["trace"] for e in eps], dtype=float)
    d = np.array([e["displacement"] for e in eps], dtype=float)
    rho, p = spearmanr(t, d)
    short, long_ = d[t <= np.median(t)], d[t > np.median(t)]
    print(f"{path}: {len(eps)} episodes, Spearman rho(trace, displacement) {rho:.3f} (p {p:.1e}); median trace "
          f"{np.median(t):g}; mean displacement at or below it {short.mean():.3f} m ({len(short)}), above it "
          f"{long_.mean() if len(long_) else float('nan'):.3f} m ({len(long_)})")
