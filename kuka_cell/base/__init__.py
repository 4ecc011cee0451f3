"""The base layer: what every node and tool shares (the interface contract, hand-written CDR for the per-step
messages, parameter specs, images, paths, cards, node processes). No simulator, no learning."""
