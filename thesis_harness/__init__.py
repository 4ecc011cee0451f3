"""The thesis harness: what reproduces and reports the thesis's experiments over the runtime (``kuka-cell
reproduce``, ``evaluate``, ``results``, ``bundle-policy``), as rl-baselines3-zoo stands beside stable-baselines3.
The thesis's own numbers (``thesis``), results across training seeds (``seeds``), training curves, execution
strips and the results pages. No node imports it (``.importlinter``)."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
