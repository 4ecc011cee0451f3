"""agent_node: a trained PPO policy that subscribes to observations and publishes gripper_shift."""
from kuka_cell.pending import not_built


def main(args=None, prog="agent_node") -> int:
    return not_built(prog, __doc__, "PPO training and the agent node are the subject of a later issue; "
                     "'kuka-cell demo' drives the simulator with a scripted controller through the same topics", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
