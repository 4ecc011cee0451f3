"""The base layer: what every node and tool shares (hand-written CDR for the per-step messages, parameter specs,
images, paths, cards, node processes; the interface contract and node helpers in ``cell_base.ros``). No
simulator, no learning."""

from cell_base import signals  # first: a program's clean stop on signals (cell_base.signals)

if signals.started_as_program():
    signals.stop_cleanly()

from cell_base.paths import contain_files  # noqa: E402

contain_files()
