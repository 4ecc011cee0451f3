"""What stands between the agent and an arm: the arm bridge (gripper shifts to a real arm's standard commands,
with the arm's safety limits)."""
