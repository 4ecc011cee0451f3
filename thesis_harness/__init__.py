"""The thesis harness: what reproduces and reports the thesis's experiments over the runtime (``kuka-cell
reproduce``, ``evaluate``, ``results``, ``bundle-policy``), as rl-baselines3-zoo stands beside stable-baselines3.
The thesis's own numbers (``thesis``), results across training seeds (``seeds``), training curves, execution
strips and the results pages. No node imports it (``.importlinter``)."""
