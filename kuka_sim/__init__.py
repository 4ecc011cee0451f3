"""kuka_sim: the simulated cell (pure core, no rclpy) and its ROS 2 node (sim_node)."""
from .cell import InvalidCommand, StepResult
from .config import CellConfig


def make_cell(config: CellConfig | None = None):
    """The world of ``config.world``: a KukaCell or a ReacherCell."""
    config = config or CellConfig()
    if config.world == "reacher":
        from .reacher import ReacherCell

        return ReacherCell(config)
    from .kuka import KukaCell

    return KukaCell(config)


__all__ = ["CellConfig", "InvalidCommand", "StepResult", "make_cell"]
