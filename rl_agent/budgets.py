"""The project's training budgets: how many env steps and evaluation episodes a policy gets at each budget
(``kuka-cell reproduce --budget``). A policy trained on fewer steps than ``full`` is labelled a reduced budget
on its card. (The thesis's own numbers are in ``thesis_harness.thesis``.)"""
from __future__ import annotations

FEATURE_BUDGETS = {
    "small": {"total_steps": {"pick": 60_000, "place": 50_000}, "episodes": 100},
    "full": {"total_steps": {"pick": 1_000_000, "place": 600_000}, "episodes": 2000},
}
"""``kuka-cell reproduce``'s budgets for the Chapter 3 tables: env steps per policy by task, evaluation episodes
per test. ``full`` is the real reproduction; a policy trained on fewer steps is a reduced budget."""


VISUAL = {
    "budgets": {"small": {"total_steps": {"kuka": 12_000, "reacher": 24_000}, "episodes": 20},
                "full": {"total_steps": {"kuka": 300_000, "reacher": 300_000}, "episodes": 200}},
    "worlds": {"kuka": [1.0, 2.0, 4.0, 5.0], "reacher": [30.0, 80.0, 100.0, 120.0, 160.0]},
    "policies": [("vanilla", "hand-crafted"), ("vanilla", "state-similarity"), ("action", "state-similarity")],
    "max_steps": 20,
}
