"""The base layer: what every node and tool shares (hand-written CDR for the per-step messages, parameter specs,
images, paths, cards, node processes; the interface contract and node helpers in ``cell_base.ros``). No
simulator, no learning."""
