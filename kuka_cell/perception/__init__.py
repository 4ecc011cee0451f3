"""kuka_cell.perception: VAE encoder of the two camera images, state-similarity reward (Chapter 4)."""
