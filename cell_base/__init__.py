"""The base layer: what every node and tool shares (hand-written CDR for the per-step messages, parameter specs,
images, paths, cards, node processes; the interface contract and node helpers in ``cell_base.ros``). No
simulator, no learning."""

from cell_base import signals
from cell_base.paths import contain_files

if signals.started_as_program():
    signals.stop_cleanly()
contain_files()
