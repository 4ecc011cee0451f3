"""The two worlds of the cell: ``make_cell(config)`` builds the one ``config.world`` names."""
from __future__ import annotations

from kuka_sim.config import CellConfig
from kuka_sim.kuka import KukaCell
from kuka_sim.reacher import ReacherCell

CELLS: dict[str, type[KukaCell] | type[ReacherCell]] = {cell.world: cell for cell in (KukaCell, ReacherCell)}
"""The cell class of each world, by ``CellConfig.world``."""


def make_cell(config: CellConfig | None = None) -> KukaCell | ReacherCell:
    """The world of ``config.world``: a KukaCell or a ReacherCell."""
    config = config or CellConfig()
    return CELLS[config.world](config)
