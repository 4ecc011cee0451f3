"""What stands between the agent and an arm: the arm bridge (gripper shifts to a real arm's standard commands,
with the arm's safety limits)."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
